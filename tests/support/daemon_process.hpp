// Test helper: a real tiltbenchd process on a free loopback port.
#pragma once

#include <algorithm>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace tiltbench::testing_support {

class DaemonProcess {
public:
    // `database`: the file, when not DIR/t.db (a disk of its own, say).
    DaemonProcess(const std::string& exe, const std::string& dir, std::vector<std::string> extra = {},
                  const std::string& database = "")
        : dir_(dir) {
        const std::string out = dir + "/daemon.out";
        std::vector<std::string> args = {exe, "--database", database.empty() ? dir + "/t.db" : database, "--token-file",
                                         dir + "/token", "--port", "0"};
        // The simulators' noise pinned (--seed 0: the drivers' own seeds 1, 2, 3), so a test sees one known
        // realization of it, unless it gives a seed or asks for the service's default, "--seed-from-clock".
        const bool clock = std::find(extra.begin(), extra.end(), "--seed-from-clock") != extra.end();
        std::erase(extra, std::string("--seed-from-clock"));
        if (!clock && std::find(extra.begin(), extra.end(), "--seed") == extra.end()) extra.insert(extra.end(), {"--seed", "0"});
        args.insert(args.end(), extra.begin(), extra.end());
        std::vector<char*> argv;
        for (auto& a : args) argv.push_back(a.data());
        argv.push_back(nullptr);
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        posix_spawn_file_actions_addopen(&fa, 2, (dir + "/daemon.err").c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
        if (posix_spawn(&pid_, exe.c_str(), &fa, nullptr, argv.data(), environ) != 0) throw std::runtime_error("spawn " + exe);
        posix_spawn_file_actions_destroy(&fa);
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(15);
        while (port < 0) {
            std::ifstream in(out);
            std::string line;
            while (std::getline(in, line))
                if (auto p = line.rfind(':'); line.rfind("tiltbenchd: listening on", 0) == 0 && p != std::string::npos)
                    port = std::stoi(line.substr(p + 1));
            if (port >= 0) break;
            int status = 0;
            if (waitpid(pid_, &status, WNOHANG) == pid_) {
                pid_ = -1;
                throw std::runtime_error("tiltbenchd exited at start: see " + dir + "/daemon.err");
            }
            if (std::chrono::steady_clock::now() > until) throw std::runtime_error("tiltbenchd did not start");
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        std::ifstream t(dir + "/token");
        std::getline(t, token);
    }
    ~DaemonProcess() {
        if (pid_ > 0) {
            ::kill(pid_, SIGKILL);
            waitpid(pid_, nullptr, 0);
        }
    }
    // SIGTERM and the exit code (-1 if it did not exit in time).
    int terminate(double timeout_s = 10.0) {
        if (pid_ <= 0) return -1;  // gone already: kill(-1) would signal every process
        ::kill(pid_, SIGTERM);
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        for (;;) {
            int status = 0;
            if (waitpid(pid_, &status, WNOHANG) == pid_) {
                pid_ = -1;
                return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
            }
            if (std::chrono::steady_clock::now() > until) return -1;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
    }
    void kill9() {
        if (pid_ <= 0) return;
        ::kill(pid_, SIGKILL);
        waitpid(pid_, nullptr, 0);
        pid_ = -1;
    }
    int pid() const { return pid_; }
    int port = -1;
    std::string token;

private:
    std::string dir_;
    pid_t pid_ = -1;
};

}  // namespace tiltbench::testing_support
