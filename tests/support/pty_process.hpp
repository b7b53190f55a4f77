// Test helper: a program on a real pseudo-terminal (forkpty), as an operator
// would run it: the test reads what it shows and types keys, Ctrl-C included
// (the line discipline turns \x03 into SIGINT, as on a real terminal).
#pragma once

#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <termios.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <string>
#include <vector>

namespace tiltbench::testing_support {

class PtyProcess {
public:
    explicit PtyProcess(std::vector<std::string> args) {
        winsize ws{};
        ws.ws_col = 120;
        ws.ws_row = 40;
        pid_ = forkpty(&master_, nullptr, nullptr, &ws);
        if (pid_ < 0) throw std::runtime_error("forkpty failed");
        if (pid_ == 0) {
            std::vector<char*> argv;
            for (auto& a : args) argv.push_back(a.data());
            argv.push_back(nullptr);
            execv(argv[0], argv.data());
            _exit(127);
        }
    }
    ~PtyProcess() {
        if (pid_ > 0) {
            ::kill(pid_, SIGKILL);
            waitpid(pid_, nullptr, 0);
        }
        if (master_ >= 0) close(master_);
    }
    PtyProcess(const PtyProcess&) = delete;
    PtyProcess& operator=(const PtyProcess&) = delete;

    // Read until `text` has appeared after offset `from` (true), or timeout.
    bool wait_for(const std::string& text, double timeout_s = 30.0, std::size_t from = 0) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (screen_.find(text, from) == std::string::npos) {
            const double left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
            if (left <= 0 || !pump(left)) return screen_.find(text, from) != std::string::npos;
        }
        return true;
    }
    // Read until `done(screen)` holds (true), or timeout.
    template <class Done>
    bool wait_until(Done done, double timeout_s = 30.0) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (!done(screen_)) {
            const double left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
            if (left <= 0 || !pump(left)) return done(screen_);
        }
        return true;
    }
    void type(const std::string& keys) {
        if (write(master_, keys.data(), keys.size()) != static_cast<ssize_t>(keys.size())) throw std::runtime_error("pty write failed");
    }
    // Wait for the exit (reading all it shows); the exit code, -1 on timeout or a signal.
    int wait_exit(double timeout_s = 30.0) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        for (;;) {
            int status = 0;
            pump(0.05);
            if (waitpid(pid_, &status, WNOHANG) == pid_) {
                pid_ = -1;
                while (pump(0.05)) {
                }
                return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
            }
            if (std::chrono::steady_clock::now() > until) return -1;
        }
    }
    const std::string& screen() const { return screen_; }  // everything shown, escapes and all
    // The terminal is in its usual cooked mode: lines and echo (as a shell expects it back).
    bool cooked() const {
        termios t{};
        return tcgetattr(master_, &t) == 0 && (t.c_lflag & ICANON) && (t.c_lflag & ECHO);
    }

private:
    // Read what is there within timeout_s; false at end of output or on timeout.
    bool pump(double timeout_s) {
        pollfd p{master_, POLLIN, 0};
        if (poll(&p, 1, static_cast<int>(timeout_s * 1000)) <= 0) return false;
        char buf[4096];
        const ssize_t n = read(master_, buf, sizeof buf);
        if (n <= 0) return false;  // EIO: the program closed the terminal
        screen_.append(buf, static_cast<std::size_t>(n));
        return true;
    }
    pid_t pid_ = -1;
    int master_ = -1;
    std::string screen_;
};

}  // namespace tiltbench::testing_support
