#include "curve.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <array>
#include <fstream>
#include <sstream>
#include <vector>

#include "transport.h"

namespace ra {

Result<CurveKeys> make_curve_keys() {
  std::array<char, 41> pub{}, sec{};
  if (zmq_curve_keypair(pub.data(), sec.data()) != 0)
    return Status::error("this libzmq has no CURVE support (built without libsodium)");
  return CurveKeys{pub.data(), sec.data()};
}

// The file is private before the secret goes into it: created 0600, or an existing one made
// 0600 first (a mode given to open() does not change a file that is already there).
Status write_curve_keys(const std::string& path, const CurveKeys& keys) {
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_NOFOLLOW | O_CLOEXEC, 0600);
  if (fd < 0) return Status::error("cannot write '" + path + "': " + std::strerror(errno));
  if (fchmod(fd, 0600) != 0) {
    close(fd);
    return Status::error("cannot make '" + path + "' private");
  }
  const std::string text =
      "# RendAsunder cluster key (CurveZMQ). Whoever holds this file can join the cluster:\n"
      "# give it to the coordinator, every worker and the gateway, and to nobody else.\n"
      "public=" + keys.public_key + "\nsecret=" + keys.secret_key + "\n";
  const bool written = write(fd, text.data(), text.size()) == ssize_t(text.size());
  if (close(fd) != 0 || !written) return Status::error("cannot write '" + path + "'");
  return {};
}

Result<CurveKeys> load_curve_keys(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::error("cannot open the cluster key '" + path + "'");
  // As ssh does with its keys: a secret others can read is no longer one.
  struct stat st {};
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & 077))
    return Status::error("the cluster key '" + path + "' can be read by others: chmod 600 it");
  CurveKeys keys;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("public=", 0) == 0) keys.public_key = line.substr(7);
    if (line.rfind("secret=", 0) == 0) keys.secret_key = line.substr(7);
  }
  std::array<uint8_t, 32> raw{};
  for (const std::string* k : {&keys.public_key, &keys.secret_key})
    if (k->size() != 40 || !zmq_z85_decode(raw.data(), k->c_str()))
      return Status::error("'" + path + "' is not a cluster key (public= and secret= lines of 40 Z85 characters; make one with rendasunder-keygen)");
  std::array<char, 41> derived{};
  if (zmq_curve_public(derived.data(), keys.secret_key.c_str()) != 0 || keys.public_key != derived.data())
    return Status::error("'" + path + "': the public key does not belong to the secret key");
  return keys;
}

void curve_server(zmq::socket_t& s, const CurveKeys& keys) {
  s.set(zmq::sockopt::curve_server, 1);
  s.set(zmq::sockopt::curve_secretkey, keys.secret_key);
  s.set(zmq::sockopt::zap_domain, "rendasunder");
}

void curve_client(zmq::socket_t& s, const CurveKeys& keys) {
  s.set(zmq::sockopt::curve_serverkey, keys.public_key);
  s.set(zmq::sockopt::curve_publickey, keys.public_key);
  s.set(zmq::sockopt::curve_secretkey, keys.secret_key);
}

ZapHandler::ZapHandler(zmq::context_t& ctx, const CurveKeys& keys) : public_key_(32, '\0') {
  zmq_z85_decode(reinterpret_cast<uint8_t*>(public_key_.data()), keys.public_key.c_str());
  zmq::socket_t socket(ctx, zmq::socket_type::rep);
  socket.set(zmq::sockopt::linger, 0);
  socket.bind("inproc://zeromq.zap.01");  // bound here, so it is there before any handshake
  thread_ = std::thread([this, s = std::move(socket)]() mutable { run(std::move(s)); });
}

ZapHandler::~ZapHandler() {
  stop_ = true;
  thread_.join();
}

// RFC 27: request [version, request id, domain, address, routing id, mechanism, credentials...],
// reply [version, request id, status code, status text, user id, metadata].
void ZapHandler::run(zmq::socket_t socket) {
  while (!stop_) {
    zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
    if (ra::poll(&item, 1, std::chrono::milliseconds(100)) == 0) continue;
    std::vector<zmq::message_t> request;
    for (bool more = true; more;) {
      zmq::message_t part;
      if (!socket.recv(part, zmq::recv_flags::none)) break;
      more = part.more();
      request.push_back(std::move(part));
    }
    if (request.size() < 6) continue;  // not a ZAP request: nothing to answer
    const bool ok = request[5].to_string() == "CURVE" && request.size() >= 7 &&
                    request[6].to_string() == public_key_;
    if (!ok) {
      log("rendasunder", "warning", -1, -1,
          "refused a connection from " + request[3].to_string() + ": not the cluster's key");
    }
    const std::string status = ok ? "200" : "400", text = ok ? "OK" : "not the cluster key";
    std::string parts[] = {"1.0", request[1].to_string(), status, text, "", ""};
    for (int i = 0; i < 6; ++i)
      (void)socket.send(zmq::buffer(parts[i]), i < 5 ? zmq::send_flags::sndmore : zmq::send_flags::none);
  }
}

}  // namespace ra
