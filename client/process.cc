#include "client/process.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace skill::client {
namespace {

int ExitCode(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

// In the child, between fork and exec: only async-signal-safe calls.
[[noreturn]] void Exec(const std::vector<std::string>& argv, const char* out, const char* err, pid_t parent) {
  prctl(PR_SET_PDEATHSIG, SIGTERM);
  if (getppid() != parent) _exit(126);  // the parent died before the line above
  // The parent may block signals for its own sigwait thread; the child starts with a clean mask.
  sigset_t none;
  sigemptyset(&none);
  sigprocmask(SIG_SETMASK, &none, nullptr);
  if (out != nullptr) {
    const int fd = open(out, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0 || dup2(fd, 1) < 0) _exit(126);
    close(fd);
  }
  if (err != nullptr) {
    const int fd = open(err, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd < 0 || dup2(fd, 2) < 0) _exit(126);
    close(fd);
  }
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  execv(args[0], args.data());
  _exit(127);
}

}  // namespace

ChildProcess::ChildProcess(std::vector<std::string> argv, const std::filesystem::path& stdout_file,
                           const std::filesystem::path& stderr_file)
    : stdout_file_(stdout_file), stderr_file_(stderr_file) {
  if (argv.empty()) throw std::runtime_error("no program to start");
  name_ = std::filesystem::path(argv[0]).filename().string();
  if (access(argv[0].c_str(), X_OK) != 0) {
    throw std::runtime_error(argv[0] + ": not an executable (" + std::strerror(errno) + "); build it first");
  }
  const std::string out = stdout_file.string(), err = stderr_file.string();
  const pid_t parent = getpid();
  pid_ = fork();
  if (pid_ < 0) throw std::runtime_error("cannot start " + name_ + ": " + std::strerror(errno));
  if (pid_ == 0) Exec(argv, out.empty() ? nullptr : out.c_str(), err.empty() ? nullptr : err.c_str(), parent);
}

ChildProcess::~ChildProcess() { Stop(); }

bool ChildProcess::Reap(bool block, int* code) {
  if (pid_ <= 0) return true;
  int status = 0;
  const pid_t r = waitpid(pid_, &status, block ? 0 : WNOHANG);
  if (r == pid_) {
    *code = ExitCode(status);
    pid_ = -1;
    return true;
  }
  return false;
}

std::string ChildProcess::WaitForListening(std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    std::ifstream f(stdout_file_);
    std::string line;
    while (std::getline(f, line)) {
      const auto at = line.find("listening on ");
      if (at == std::string::npos) continue;
      std::istringstream words(line.substr(at + 13));
      std::string address;
      if (words >> address && address.find(':') != std::string::npos) return address;
    }
    int code = 0;
    if (Reap(false, &code)) {
      throw std::runtime_error(name_ + " exited with code " + std::to_string(code) + " at start" +
                               (stderr_file_.empty() ? std::string() : "; see " + stderr_file_.string()));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  throw std::runtime_error(name_ + " did not report its address within " + std::to_string(timeout.count()) + " s");
}

int ChildProcess::Wait(std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  int code = 0;
  while (!Reap(false, &code)) {
    if (std::chrono::steady_clock::now() > deadline) {
      Stop(std::chrono::seconds(2));
      throw std::runtime_error(name_ + " did not finish within " + std::to_string(timeout.count()) + " s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return code;
}

int ChildProcess::Stop(std::chrono::seconds grace) {
  if (pid_ <= 0) return -1;
  kill(pid_, SIGTERM);
  const auto deadline = std::chrono::steady_clock::now() + grace;
  int code = 0;
  while (!Reap(false, &code)) {
    if (std::chrono::steady_clock::now() > deadline) {
      kill(pid_, SIGKILL);
      Reap(true, &code);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return code;
}

int RunToEnd(std::vector<std::string> argv, const std::filesystem::path& stdout_file,
             const std::filesystem::path& stderr_file, std::chrono::seconds timeout) {
  ChildProcess child(std::move(argv), stdout_file, stderr_file);
  return child.Wait(timeout);
}

std::filesystem::path DefaultBinDir() {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::filesystem::current_path() : self.parent_path().parent_path();
}

}  // namespace skill::client
