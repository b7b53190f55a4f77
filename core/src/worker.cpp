#include "tiltbench/core/worker.hpp"

#include <chrono>

namespace tiltbench::core {

Worker::~Worker() { stop(); }

void Worker::start(std::function<void()> body) {
    if (thread_.joinable()) return;
    stop_ = false;
    thread_ = std::thread(std::move(body));
}

void Worker::ask_stop() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        stop_ = true;
    }
    cv_.notify_all();
}

void Worker::join() {
    if (thread_.joinable()) thread_.join();
}

void Worker::wake() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        woken_ = true;
    }
    cv_.notify_all();
}

bool Worker::rest(double seconds) {
    std::unique_lock<std::mutex> lock(mu_);
    const bool ended = cv_.wait_for(lock, std::chrono::duration<double>(seconds), [&] { return woken_ || stop_.load(); });
    woken_ = false;
    return !ended;
}

}  // namespace tiltbench::core
