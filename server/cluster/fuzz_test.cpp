// Fuzzing every decoder that reads a cluster socket (issue 16): the coordinator's client port
// (FrameRequest, DatasetQuery) and worker port (WorkerMessage), a worker's coordinator link
// (CoordinatorMessage) and tile port (PeerMessage), and the clients' FrameResult and DatasetReply.
// The seeds are the real traffic of the in-process cluster (cluster_harness.h) over a few frames
// of every kind and the dataset queries of each kind; a seeded mutator flips,
// overwrites, cuts, repeats and splices them. Every mutant must decode to a message or to an error,
// never crash (this runs under ASan and UBSan too), and a message that decodes must survive its
// own round trip. Then mutants that decode are delivered to a cluster in the middle of its frames,
// and its frames must still be right.
//
// RENDASUNDER_FUZZ_ITERATIONS sets the mutants per decoder (`make bench` runs many more) and
// RENDASUNDER_FUZZ_SEED the mutator's seed; a failure prints both.
#include <cstdlib>
#include <map>

#include "cluster_harness.h"

namespace ra {
namespace {

using namespace test;
using Channel = Cluster::Channel;

int64_t env_or(const char* name, int64_t fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoll(v) : fallback;
}
const int64_t kIterations = env_or("RENDASUNDER_FUZZ_ITERATIONS", 20000);
const uint64_t kSeed = uint64_t(env_or("RENDASUNDER_FUZZ_SEED", 16));

std::string describe() {
  return "RENDASUNDER_FUZZ_SEED=" + std::to_string(kSeed) +
         " RENDASUNDER_FUZZ_ITERATIONS=" + std::to_string(kIterations);
}

// The cluster's traffic over frames of every kind, by channel.
std::map<Channel, std::vector<std::string>> capture(const DataDir& data) {
  std::map<Channel, std::vector<std::string>> seeds;
  CoordinatorCoreOptions o;
  o.slice_pixels = 96 * 24;  // some frames in strips
  Cluster cluster(data, 3, o);
  cluster.tap = [&](Channel c, const std::string& bytes) { seeds[c].push_back(bytes); };
  for (int w = 0; w < 3; ++w) cluster.from_worker(w, cluster.workers[w]->on_connect(cluster.now));
  cluster.deliver();  // registrations and welcomes
  const std::vector<Camera> cams = cameras(data.volume, 4, 11);
  uint64_t id = 0;
  for (const Camera& c : cams)
    for (Mode mode : {Mode::composite, Mode::mip}) {
      RenderSettings s = small();
      s.mode = mode;
      s.shading = id % 3 == 0;
      s.resolution_level = int(id % 4);
      if (s.resolution_level > 0) s.width = 48, s.height = 36;  // not in strips
      if (id % 5 == 4) s.clip = {{0, 0, 1}, 0.1f};
      ++id;
      cluster.request(id, c, s, /*body=*/id == 1, "s" + std::to_string(id % 2));
      cluster.run(id);
    }
  cluster.request(++id, cams[0], small(), false, "s", /*timeout_ms=*/0);
  cluster.run(id);
  // A worker that lost its transfer functions answers with an error and the frame is re-planned.
  WorkerCoreOptions fresh;
  fresh.data_dir = data.dir.string();
  fresh.threads = 1;
  cluster.workers[1] = std::make_unique<WorkerCore>(fresh, Cluster::endpoint(1));
  cluster.from_worker(1, cluster.workers[1]->on_connect(cluster.now));
  cluster.request(++id, cams[1], small(), false);
  cluster.run(id);
  for (const auto& [c, list] : seeds) RA_CHECK(!list.empty());
  return seeds;
}

// The dataset queries of each kind (a listing, a dataset, an unknown one, a refused id) and the
// coordinator's replies, as its shell passes them.
struct QueryTraffic {
  std::vector<std::string> queries, replies;
};
QueryTraffic capture_queries(const DataDir& data) {
  QueryTraffic t;
  Cluster cluster(data, 1);
  for (const DatasetQuery& q : {DatasetQuery{1, ""}, DatasetQuery{2, "vol"},
                                DatasetQuery{3, "nope"}, DatasetQuery{4, "../vol"}}) {
    const std::string bytes = encode(q);
    t.queries.push_back(bytes);
    t.replies.push_back(encode(cluster.coordinator.on_query(decode_dataset_query(bytes),
                                                            cluster.now, dataset_query_id(bytes))));
  }
  return t;
}

const DataDir& data() {
  static const DataDir d("blobs:32");
  return d;
}
const std::map<Channel, std::vector<std::string>>& seeds() {
  static const auto s = capture(data());
  return s;
}
const QueryTraffic& query_seeds() {
  static const auto s = capture_queries(data());
  return s;
}

// One mutant of `s`: one to four edits, some of them protobuf-shaped (a varint of 2^63, a length
// that overruns), with bytes spliced in from another seed of the pool.
std::string mutate(std::string s, const std::vector<std::string>& pool, std::mt19937_64& rng) {
  auto below = [&](size_t n) { return n ? size_t(rng() % n) : 0; };
  static const uint8_t interesting[] = {0x00, 0x01, 0x7f, 0x80, 0xff, 0x08, 0x10, 0x12, 0x1a, 0x22};
  const int edits = 1 + int(rng() % 4);
  for (int e = 0; e < edits; ++e) {
    const size_t at = below(s.size() + 1);
    switch (rng() % 9) {
      case 0:
        if (!s.empty()) s[below(s.size())] ^= char(1 << (rng() % 8));
        break;
      case 1:
        if (!s.empty()) s[below(s.size())] = char(rng());
        break;
      case 2:
        if (!s.empty()) s[below(s.size())] = char(interesting[rng() % sizeof interesting]);
        break;
      case 3:
        s.erase(at, 1 + below(64));
        break;
      case 4:
        s.insert(at, 1 + below(16), char(rng()));
        break;
      case 5:
        s.resize(below(s.size() + 1));
        break;
      case 6:
        if (!s.empty()) {
          const size_t from = below(s.size()), n = 1 + below(std::min<size_t>(s.size() - from, 256));
          s.insert(at, s.substr(from, n));
        }
        break;
      case 7: {
        const std::string& other = pool[below(pool.size())];
        const size_t from = below(other.size()), n = below(other.size() - from + 1);
        s.replace(at, below(s.size() - at + 1), other.substr(from, n));
        break;
      }
      default:
        s.replace(at, below(std::min<size_t>(10, s.size() - at + 1)),
                  std::string("\xff\xff\xff\xff\xff\xff\xff\xff\x7f", 9));
        break;
    }
  }
  return s;
}

// Mutants of one channel's seeds through its decoder: each is an error or a message whose
// encoding decodes again to the same encoding.
template <class Decode>
void fuzz_decoder(const std::vector<std::string>& pool, uint64_t stream, Decode decode,
                  const char* what) {
  std::mt19937_64 rng(kSeed + stream);
  int64_t decoded = 0;
  for (int64_t i = 0; i < kIterations; ++i) {
    const std::string mutant = mutate(pool[size_t(rng() % pool.size())], pool, rng);
    auto m = decode(mutant);
    if (!m.ok()) {
      ASSERT_FALSE(m.message().empty()) << what << ": an error without a message; " << describe();
      continue;
    }
    ++decoded;
    const std::string once = encode(*m);
    auto again = decode(once);
    ASSERT_TRUE(again.ok()) << what << " accepted a mutant its own encoding fails: "
                            << again.message() << "; iteration " << i << ", " << describe();
    ASSERT_EQ(encode(*again), once) << what << ": round trip changed; iteration " << i;
  }
  std::printf("%s: %lld mutants of %zu seeds, %lld decoded\n", what, (long long)kIterations,
              pool.size(), (long long)decoded);
  // Most mutants must be refused, and some accepted: else the mutator does not reach the checks.
  EXPECT_GT(decoded, 0) << what;
  EXPECT_LT(decoded, kIterations) << what;
}
template <class Decode>
void fuzz_decoder(Channel channel, Decode decode, const char* what) {
  fuzz_decoder(seeds().at(channel), uint64_t(channel), decode, what);
}

TEST(Fuzz, FrameRequests) {
  fuzz_decoder(Channel::request, decode_frame_request, "decode_frame_request");
}
TEST(Fuzz, WorkerMessages) {
  fuzz_decoder(Channel::to_coordinator, decode_worker_message, "decode_worker_message");
}
TEST(Fuzz, CoordinatorMessages) {
  fuzz_decoder(Channel::to_worker, decode_coordinator_message, "decode_coordinator_message");
}
TEST(Fuzz, PeerMessages) {
  fuzz_decoder(Channel::to_peer, decode_peer_message, "decode_peer_message");
}
TEST(Fuzz, FrameResults) {
  fuzz_decoder(Channel::result, decode_frame_result, "decode_frame_result");
}
TEST(Fuzz, DatasetQueries) {
  fuzz_decoder(query_seeds().queries, 100, decode_dataset_query, "decode_dataset_query");
}
TEST(Fuzz, DatasetReplies) {
  fuzz_decoder(query_seeds().replies, 101, decode_dataset_reply, "decode_dataset_reply");
}

// Mutants that decode, delivered mid-frame: requests and dataset queries (whose every answer the
// client's decoder takes) to the coordinator's client port, worker
// messages to its worker port (as a registered worker, and as a stranger), peer messages to a
// worker's tile port. Afterwards every frame is still the single-process render.
TEST(Fuzz, TheClusterSurvivesMutantsMidFrame) {
  CoordinatorCoreOptions o;
  o.max_frame_samples = 2e7;  // mutated requests stay cheap
  o.slice_pixels = 96 * 24;
  Cluster cluster(data(), 3, o);
  std::mt19937_64 rng(kSeed);
  const Camera c = cameras(data().volume, 1, 3)[0];
  const int64_t rounds = std::max<int64_t>(kIterations / 100, 10);
  int64_t delivered = 0;
  for (int64_t round = 0; round < rounds; ++round) {
    cluster.request(uint64_t(1000 + round), c, small(), round == 0, "clean");
    cluster.from_coordinator(cluster.coordinator.tick(cluster.now));
    cluster.deliver();  // plans out; workers projecting
    for (int k = 0; k < 8; ++k) {
      const Channel ch = std::array{Channel::request, Channel::to_coordinator, Channel::to_peer}[rng() % 3];
      const auto& pool = seeds().at(ch);
      const std::string mutant = mutate(pool[size_t(rng() % pool.size())], pool, rng);
      const int w = int(rng() % 3);
      if (ch == Channel::request) {
        auto r = decode_frame_request(mutant);
        delivered += r.ok();
        cluster.from_coordinator(cluster.coordinator.on_request("mallory", std::move(r), cluster.now));
      } else if (ch == Channel::to_coordinator) {
        auto m = decode_worker_message(mutant);
        if (!m.ok() || std::holds_alternative<Registration>(*m)) continue;  // rogue workers: hostile_peers
        ++delivered;
        const std::string from = rng() % 2 ? Cluster::routing_id(w) : "stranger";
        cluster.from_coordinator(cluster.coordinator.on_worker(from, std::move(m), cluster.now));
      } else {
        // A forged brick that decodes is installed where one is awaited: only CURVE keeps those
        // out (deploy/README.md), so tile batches alone here.
        auto m = decode_peer_message(mutant);
        if (m.ok() && !std::holds_alternative<TileBatch>(*m)) continue;
        delivered += m.ok();
        cluster.from_worker(w, cluster.workers[w]->on_peer(std::move(m), cluster.now));
      }
    }
    const auto& queries = query_seeds().queries;
    const std::string query = mutate(queries[size_t(rng() % queries.size())], queries, rng);
    auto q = decode_dataset_query(query);
    delivered += q.ok();
    const DatasetReply reply =
        cluster.coordinator.on_query(std::move(q), cluster.now, dataset_query_id(query));
    ASSERT_TRUE(decode_dataset_reply(encode(reply)).ok()) << describe();
    cluster.run(cluster.results.size() + 1);  // the clean frame, or a mutant's answer, or both
  }
  EXPECT_GT(delivered, 0);
  // Whatever came, the next frames are right (after the answers still owed to mutants).
  const uint64_t after = 0xafe7000000000000;
  for (uint64_t id = after; id < after + 3; ++id) cluster.request(id, c, small(), false, "after");
  auto answered = [&](uint64_t id) {
    return std::any_of(cluster.results.begin(), cluster.results.end(),
                       [&](const FrameResult& r) { return r.request_id == id; });
  };
  for (int i = 0; i < 200 && !answered(after + 2); ++i) cluster.run(cluster.results.size() + 1, 1000);
  for (uint64_t id = after; id < after + 3; ++id) {
    ASSERT_TRUE(answered(id)) << describe();
    expect_right(cluster.result(id), data().volume, c, small());
  }
}

}  // namespace
}  // namespace ra
