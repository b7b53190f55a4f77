// A thread of its own that works in rounds and rests between them: the
// skeleton of the Replicator (central/) and of each Publisher (publish/).
// start() runs the body once on the thread; the body loops until
// stopping(), resting with rest(). wake() ends a rest at once; stop() asks
// the body to end (a rest returns at once) and joins it.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>

namespace tiltbench::core {

class Worker {
public:
    Worker() = default;
    ~Worker();  // stops
    Worker(const Worker&) = delete;
    Worker& operator=(const Worker&) = delete;

    void start(std::function<void()> body);  // none while one runs
    void ask_stop();  // stopping() from now on; a rest under way ends
    void join();      // waits for the body to end
    void stop() {
        ask_stop();
        join();
    }
    void wake();  // a rest under way ends at once (or the next one does)
    bool stopping() const { return stop_.load(); }
    const std::atomic<bool>& stop_flag() const { return stop_; }  // for a call that polls it (a connect)
    // Rests up to `seconds`: true when they passed, false when woken or stopping.
    bool rest(double seconds);

private:
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::mutex mu_;
    std::condition_variable cv_;
    bool woken_ = false;
};

}  // namespace tiltbench::core
