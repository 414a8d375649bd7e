#pragma once
// What the `mneu view` tests share: the server as a child process (its URL read from its output, stopped
// by a signal), raw HTTP/1.1 over a socket (the request target exactly as written: nothing normalises
// it on the way), the viewer's mesh payload decoded, and base64.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstring>
#include <map>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

namespace view_test {

inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// `mneu ARGS...` with stdout and stderr on one pipe. ready() waits for the "http://HOST:PORT/" line.
class Process {
 public:
  explicit Process(const std::vector<std::string>& args) {
    int fd[2];
    if (pipe(fd) != 0) return;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fd[1], 1);
      dup2(fd[1], 2);
      close(fd[0]);
      close(fd[1]);
      std::vector<char*> argv;
      static std::string cli = MNEU_CLI;
      argv.push_back(cli.data());
      std::vector<std::string> copy = args;
      for (auto& a : copy) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(cli.c_str(), argv.data());
      _exit(127);
    }
    close(fd[1]);
    fd_ = fd[0];
  }
  ~Process() {
    if (pid_ > 0 && status_ < -1) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (fd_ >= 0) close(fd_);
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  // Reads output until the server prints its URL (true, port() set) or exits or `timeout` passes.
  bool ready(double timeout = 60) {
    const auto t0 = std::chrono::steady_clock::now();
    static const std::regex url(R"(http://[^ /]+:(\d+)/)");
    while (seconds_since(t0) < timeout) {
      std::smatch m;
      if (std::regex_search(out_, m, url)) {
        port_ = std::stoi(m[1].str());
        return true;
      }
      if (!read_some(200)) return false;
    }
    return false;
  }
  int port() const { return port_; }
  const std::string& output() const { return out_; }

  // Sends `sig` and waits up to `timeout` s for the exit; the exit status, or -1 (killed after the
  // timeout, or ended by a signal).
  int stop(int sig = SIGTERM, double timeout = 30) {
    if (pid_ <= 0) return -1;
    kill(pid_, sig);
    return wait(timeout);
  }
  int wait(double timeout) {
    const auto t0 = std::chrono::steady_clock::now();
    while (seconds_since(t0) < timeout) {
      int st = 0;
      if (waitpid(pid_, &st, WNOHANG) == pid_) {
        while (read_some(50)) {
        }
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        return status_;
      }
      read_some(50);
    }
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    status_ = -1;
    return -1;
  }

 private:
  // Appends what is there within `ms`; false at the end of the output.
  bool read_some(int ms) {
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, ms) <= 0) return true;
    char buf[4096];
    const ssize_t n = read(fd_, buf, sizeof buf);
    if (n <= 0) return false;
    out_.append(buf, std::size_t(n));
    return true;
  }
  pid_t pid_ = -1;
  int fd_ = -1, port_ = 0, status_ = -2;
  std::string out_;
};

struct Reply {
  int status = 0;
  std::string headers, body;
};

// Sends `request` as it is to 127.0.0.1:port and reads the reply to the end (the requests say
// Connection: close).
inline Reply raw_request(int port, const std::string& request) {
  Reply r;
  const int s = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(std::uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(s);
    return r;
  }
  for (std::size_t sent = 0; sent < request.size();) {
    const ssize_t n = send(s, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;  // the server may refuse a large body before it has read it all
    sent += std::size_t(n);
  }
  std::string all;
  char buf[65536];
  for (ssize_t n; (n = recv(s, buf, sizeof buf, 0)) > 0;) all.append(buf, std::size_t(n));
  close(s);
  const auto sp = all.find(' '), end = all.find("\r\n\r\n");
  if (sp == std::string::npos || end == std::string::npos) return r;
  r.status = std::atoi(all.c_str() + sp + 1);
  r.headers = all.substr(0, end);
  r.body = all.substr(end + 4);
  return r;
}

inline Reply get(int port, const std::string& target, const std::string& host = "127.0.0.1") {
  return raw_request(port, "GET " + target + " HTTP/1.1\r\nHost: " + host + ":" + std::to_string(port) +
                               "\r\nConnection: close\r\n\r\n");
}

inline Reply post(int port, const std::string& target, const std::string& body,
                  const std::string& type = "application/json") {
  return raw_request(port, "POST " + target + " HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) +
                               "\r\nContent-Type: " + type + "\r\nContent-Length: " + std::to_string(body.size()) +
                               "\r\nConnection: close\r\n\r\n" + body);
}

// The viewer's mesh payload (tools/cli/view_data.hpp), read by its format here.
struct Payload {
  nlohmann::json header;
  std::map<std::string, std::vector<float>> f32;
  std::map<std::string, std::vector<std::uint32_t>> u32;
  std::map<std::string, std::vector<std::uint8_t>> u8;
  bool ok = false;
};

inline Payload decode_payload(const std::string& b) {
  Payload p;
  if (b.size() < 8 || b.compare(0, 4, "MNV1") != 0) return p;
  std::uint32_t L = 0;
  for (int k = 0; k < 4; ++k) L |= std::uint32_t(std::uint8_t(b[4 + k])) << (8 * k);
  if (8 + std::size_t(L) > b.size()) return p;
  p.header = nlohmann::json::parse(b.substr(8, L));
  const std::size_t base = 8 + L;
  for (const auto& a : p.header["arrays"]) {
    const std::string name = a["name"], type = a["type"];
    const std::size_t n = a["count"], off = base + a["offset"].get<std::size_t>();
    const std::size_t size = type == "u8" ? 1 : 4;
    if (off + n * size > b.size()) return p;
    if (type == "f32") {
      p.f32[name].resize(n);
      std::memcpy(p.f32[name].data(), b.data() + off, n * 4);
    } else if (type == "u32") {
      p.u32[name].resize(n);
      std::memcpy(p.u32[name].data(), b.data() + off, n * 4);
    } else {
      p.u8[name].assign(b.begin() + std::ptrdiff_t(off), b.begin() + std::ptrdiff_t(off + n));
    }
  }
  p.ok = true;
  return p;
}

inline std::string unbase64(const std::string& s) {
  auto val = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    return c == '+' ? 62 : c == '/' ? 63 : -1;
  };
  std::string out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (char c : s) {
    const int v = val(c);
    if (v < 0) continue;  // '=' padding
    acc = (acc << 6) | std::uint32_t(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(char((acc >> bits) & 0xFF));
    }
  }
  return out;
}

}  // namespace view_test
