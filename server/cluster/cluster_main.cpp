// rendasunder-cluster: a coordinator and N workers on this host, in the foreground; SIGINT or
// SIGTERM stops them all.
#include <sched.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "bricks.h"
#include "load_balancer.h"
#include "signals.h"

namespace {

// Replication 1 needs every brick somewhere: each worker's share of a dataset's bricks must fit
// its memory budget. Checked for every dataset at start, so a budget that is too small is an
// error now rather than an out-of-memory kill in the middle of a frame.
void check_budgets(const std::string& data, int workers, long long budget, int brick_edge) {
  if (budget <= 0) return;
  for (const auto& entry : std::filesystem::directory_iterator(data)) {
    const std::string id = entry.path().filename().string();
    if (id.empty() || id[0] == '.' || !std::filesystem::exists(entry.path() / "meta.json")) continue;
    auto meta = ra::read_meta((entry.path() / "meta.json").string());
    if (!meta.ok()) continue;  // the coordinator reports it when the dataset is asked for
    const int edge = brick_edge > 0 ? brick_edge : ra::auto_brick_edge(meta->bits).edge;
    long long bricks = 1, largest = meta->bits / 8;
    for (int a = 0; a < 3; ++a) {
      const int cells = meta->dims[a] - 1;
      bricks *= (cells + edge - 1) / edge;
      largest *= std::min(edge, cells) + 3;
    }
    const long long share = (bricks + workers - 1) / workers;
    if (ra::brick_slots(budget, largest) < share) {
      const long long need = (share * largest * 4 / 3 + (1 << 20) - 1) >> 20;
      std::fprintf(stderr,
                   "rendasunder-cluster: error: dataset '%s' has %lld bricks of up to %lld KiB: "
                   "each of %d workers must hold %lld of them (%lld MiB, three quarters of its "
                   "budget), more than --memory-budget %lld MiB allows; give a budget of at least "
                   "%lld MiB or more workers\n",
                   id.c_str(), bricks, largest >> 10, workers, share, (share * largest) >> 20,
                   budget >> 20, need);
      std::exit(2);
    }
  }
}

// The processes share this host's cores: an OpenMP thread with nothing to do sleeps instead of
// spinning for the next parallel region, which would take a core from a process with work
// (200x150 frames took 1.7-2x as long). An OMP_WAIT_POLICY in the environment stays. `cpus`, if
// any: the only ones it runs on.
pid_t spawn(const std::vector<std::string>& args, const std::vector<int>& cpus = {}) {
  pid_t pid = fork();
  if (pid == 0) {
    setenv("OMP_WAIT_POLICY", "PASSIVE", 0);
    if (!cpus.empty()) {
      cpu_set_t set;
      CPU_ZERO(&set);
      for (int c : cpus) CPU_SET(c, &set);
      (void)sched_setaffinity(0, sizeof set, &set);
    }
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    std::perror(("rendasunder-cluster: cannot start " + args[0]).c_str());
    _exit(127);
  }
  return pid;
}

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "rendasunder-cluster: error: %s\nusage: rendasunder-cluster --workers N "
               "[--threads T] [--replication R] [--lb-threshold X] [--memory-budget BYTES] "
               "[--max-frame-samples S] [--brick-edge E] [--curve-key FILE] --data DIR [--port P]\n",
               why.c_str());
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  int workers = 0, port = 7000, brick_edge = 0;
  std::string threads = "0", replication, threshold = "0.8", budget = "0", data, key;
  std::vector<std::string> coordinator_extra;  // passed through as they are
  for (int i = 1; i < argc; ++i) {
    std::string f = argv[i];
    if (i + 1 >= argc) usage(f + " needs a value");
    std::string v = argv[++i];
    if (f == "--workers") workers = std::atoi(v.c_str());
    else if (f == "--threads") threads = v;
    else if (f == "--replication") replication = v;
    else if (f == "--lb-threshold") threshold = v;
    else if (f == "--data") data = v;
    else if (f == "--memory-budget") budget = v;
    else if (f == "--curve-key") key = v;
    else if (f == "--max-frame-samples") coordinator_extra.insert(coordinator_extra.end(), {f, v});
    else if (f == "--brick-edge") {
      brick_edge = ra::brick_edge_option(v);
      coordinator_extra.insert(coordinator_extra.end(), {f, v});
    }
    else if (f == "--port") port = std::atoi(v.c_str());
    else usage("unknown option '" + f + "'");
  }
  if (workers < 1 || workers > 256) usage("--workers must be between 1 and 256");
  if (data.empty() || !std::filesystem::is_directory(data)) usage("--data must name a directory");
  if (port < 1 || port > 65534) usage("--port must be between 1 and 65534");
  if (replication.empty()) replication = workers > 1 ? "2" : "1";  // the coordinator's default
  if (std::atof(replication.c_str()) > workers) usage("--replication must not exceed --workers");
  if (brick_edge < 0) usage("--brick-edge must be 8..1024");
  check_budgets(data, workers, std::atoll(budget.c_str()), brick_edge);
  const auto bin = std::filesystem::read_symlink("/proc/self/exe").parent_path();
  ra::stop_on_signals();
  std::vector<pid_t> children;
  std::vector<std::string> curve;
  if (!key.empty()) curve = {"--curve-key", key};
  auto with_key = [&](std::vector<std::string> args) {
    args.insert(args.end(), curve.begin(), curve.end());
    return args;
  };
  std::vector<std::string> coordinator_args = {(bin / "rendasunder-coordinator").string(),
                                               "--data", data, "--port", std::to_string(port),
                                               "--replication", replication, "--lb-threshold",
                                               threshold};
  coordinator_args.insert(coordinator_args.end(), coordinator_extra.begin(), coordinator_extra.end());
  pid_t coordinator = spawn(with_key(coordinator_args));
  children.push_back(coordinator);
  // Where the workers' threads fit this host's cores, each worker has cores of its own. The
  // image partition gives each a band by its last measured speed; a worker the OS moves between
  // cores of unequal speed (a shared host's) defeats that: the MRI at 800x600 took 85-115 ms a
  // frame unpinned, 60-64 pinned (measured balance 0.77-0.96, then 0.94-1.0).
  std::vector<int> cores;
  cpu_set_t allowed;
  if (sched_getaffinity(0, sizeof allowed, &allowed) == 0)
    for (int c = 0; c < CPU_SETSIZE; ++c)
      if (CPU_ISSET(c, &allowed)) cores.push_back(c);
  const int per_worker = std::atoi(threads.c_str());
  const bool pin = per_worker > 0 && int64_t(per_worker) * workers <= int64_t(cores.size());
  for (int w = 0; w < workers; ++w) {
    std::vector<int> own;
    if (pin) own.assign(cores.begin() + w * per_worker, cores.begin() + (w + 1) * per_worker);
    children.push_back(spawn(with_key({(bin / "rendasunder-worker").string(), "--coordinator",
                                       "tcp://127.0.0.1:" + std::to_string(port + 1), "--data",
                                       data, "--threads", threads, "--memory-budget", budget}),
                             own));
  }
  if (pin)
    std::fprintf(stderr, "rendasunder-cluster: each worker on %d core%s of its own\n", per_worker,
                 per_worker > 1 ? "s" : "");
  int status = 0;
  while (!ra::stop_flag()) {
    if (waitpid(coordinator, &status, WNOHANG) == coordinator) {
      std::fprintf(stderr, "rendasunder-cluster: the coordinator exited; stopping\n");
      children.erase(children.begin());
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  for (pid_t p : children) kill(p, SIGTERM);
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(3);
  for (pid_t p : children) {
    while (waitpid(p, nullptr, WNOHANG) == 0 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    kill(p, SIGKILL);
    waitpid(p, nullptr, WNOHANG);
  }
  return 0;
}
