// Test helper: a real tiltbench-sim process. Starts it, reads the endpoints
// it prints, sends it commands on stdin ("fault SPEC", "clear"), and stops it.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

extern char** environ;

namespace tiltbench::testing_support {

class SimProcess {
public:
    explicit SimProcess(const std::string& exe, std::vector<std::string> args = {}) {
        int in[2], out[2];
        if (pipe(in) != 0 || pipe(out) != 0) throw std::runtime_error("pipe");
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_adddup2(&fa, in[0], 0);
        posix_spawn_file_actions_adddup2(&fa, out[1], 1);
        posix_spawn_file_actions_addclose(&fa, in[1]);
        posix_spawn_file_actions_addclose(&fa, out[0]);
        std::vector<std::string> all = {exe};
        all.insert(all.end(), args.begin(), args.end());
        std::vector<char*> argv;
        for (auto& a : all) argv.push_back(a.data());
        argv.push_back(nullptr);
        if (posix_spawn(&pid_, exe.c_str(), &fa, nullptr, argv.data(), environ) != 0)
            throw std::runtime_error("cannot start " + exe);
        posix_spawn_file_actions_destroy(&fa);
        close(in[0]);
        close(out[1]);
        stdin_ = in[1];
        stdout_ = out[0];
        // Read the endpoint lines until "ready" (10 s at most).
        for (;;) {
            const std::string line = read_line(10.0);
            if (line == "ready") break;
            if (line.rfind("tcp ", 0) == 0) {
                const auto colon = line.find(':'), space = line.find(' ', colon);
                tcp_port = std::stoi(line.substr(colon + 1, space - colon - 1));
            } else if (line.rfind("rtu ", 0) == 0) {
                // rtu LABEL PATH slave N
                const auto a = line.find(' ', 4), b = line.find(' ', a + 1);
                rtu[line.substr(4, a - 4)] = line.substr(a + 1, b - a - 1);
            }
        }
    }
    ~SimProcess() { stop(); }
    SimProcess(const SimProcess&) = delete;
    SimProcess& operator=(const SimProcess&) = delete;

    void send(const std::string& command) {
        const std::string line = command + "\n";
        if (write(stdin_, line.data(), line.size()) < 0) throw std::runtime_error("write to sim");
        read_line(5.0);  // its acknowledgement
    }
    // SIGKILL: the devices vanish mid-conversation.
    void kill_now() {
        if (pid_ > 0) {
            ::kill(pid_, SIGKILL);
            waitpid(pid_, nullptr, 0);
            pid_ = -1;
        }
    }
    void stop() {
        if (pid_ > 0) {
            ::kill(pid_, SIGTERM);
            waitpid(pid_, nullptr, 0);
            pid_ = -1;
        }
        if (stdin_ >= 0) close(stdin_);
        if (stdout_ >= 0) close(stdout_);
        stdin_ = stdout_ = -1;
    }

    int tcp_port = -1;
    std::map<std::string, std::string> rtu;  // label -> /dev/pts/N

private:
    std::string read_line(double timeout_s) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        std::string line;
        for (;;) {
            pollfd p{stdout_, POLLIN, 0};
            const int left =
                static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now()).count());
            if (left <= 0 || poll(&p, 1, left) <= 0) throw std::runtime_error("tiltbench-sim said nothing in time");
            char c;
            if (read(stdout_, &c, 1) != 1) throw std::runtime_error("tiltbench-sim exited");
            if (c == '\n') return line;
            line += c;
        }
    }
    pid_t pid_ = -1;
    int stdin_ = -1, stdout_ = -1;
};

}  // namespace tiltbench::testing_support
