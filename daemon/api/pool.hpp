// A fixed set of things, one a worker (database connections): lease()
// waits until one is free; the lease is one thread's while it lives and
// gives the thing back when it goes.
#pragma once

#include <condition_variable>
#include <mutex>
#include <utility>
#include <vector>

namespace tiltbench::daemon {

template <class T>
class Pool {
public:
    explicit Pool(std::vector<T> items) : free_(std::move(items)) {}

    class Lease {
    public:
        Lease(Pool& pool, T item) : pool_(pool), item_(std::move(item)) {}
        ~Lease() { pool_.give_back(std::move(item_)); }
        Lease(const Lease&) = delete;
        Lease& operator=(const Lease&) = delete;
        T& operator*() { return item_; }
        T* operator->() { return &item_; }

    private:
        Pool& pool_;
        T item_;
    };

    Lease lease() {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return !free_.empty(); });
        T item = std::move(free_.back());
        free_.pop_back();
        return Lease(*this, std::move(item));
    }

private:
    void give_back(T item) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            free_.push_back(std::move(item));
        }
        cv_.notify_one();
    }
    std::mutex mu_;
    std::condition_variable cv_;
    std::vector<T> free_;
};

}  // namespace tiltbench::daemon
