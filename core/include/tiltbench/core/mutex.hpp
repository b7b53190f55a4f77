// A mutex and its locks that Clang's thread-safety analysis understands
// (-Wthread-safety, the sanitizer build): a member marked
// TB_GUARDED_BY(mu_) read or written without mu_ held does not build
// there. Under GCC the marks are nothing and these are std::mutex.
#pragma once

#include <condition_variable>
#include <mutex>
#include <utility>

#if defined(__clang__)
#define TB_THREAD_ANNOTATION(x) __attribute__((x))
#else
#define TB_THREAD_ANNOTATION(x)
#endif

#define TB_CAPABILITY(x) TB_THREAD_ANNOTATION(capability(x))
#define TB_SCOPED_CAPABILITY TB_THREAD_ANNOTATION(scoped_lockable)
#define TB_GUARDED_BY(x) TB_THREAD_ANNOTATION(guarded_by(x))
#define TB_REQUIRES(...) TB_THREAD_ANNOTATION(requires_capability(__VA_ARGS__))
#define TB_EXCLUDES(...) TB_THREAD_ANNOTATION(locks_excluded(__VA_ARGS__))
#define TB_ACQUIRE(...) TB_THREAD_ANNOTATION(acquire_capability(__VA_ARGS__))
#define TB_RELEASE(...) TB_THREAD_ANNOTATION(release_capability(__VA_ARGS__))
#define TB_NO_ANALYSIS TB_THREAD_ANNOTATION(no_thread_safety_analysis)

namespace tiltbench::core {

class TB_CAPABILITY("mutex") Mutex {
public:
    void lock() TB_ACQUIRE() { m_.lock(); }
    void unlock() TB_RELEASE() { m_.unlock(); }

private:
    std::mutex m_;
};

// Held for its scope.
class TB_SCOPED_CAPABILITY Lock {
public:
    explicit Lock(Mutex& m) TB_ACQUIRE(m) : m_(m) { m_.lock(); }
    ~Lock() TB_RELEASE() { m_.unlock(); }
    Lock(const Lock&) = delete;
    Lock& operator=(const Lock&) = delete;

private:
    Mutex& m_;
};

// Held for its scope, but for where it lets go and takes it again.
class TB_SCOPED_CAPABILITY UniqueLock {
public:
    explicit UniqueLock(Mutex& m) TB_ACQUIRE(m) : m_(m) { m_.lock(); }
    ~UniqueLock() TB_RELEASE() {
        if (held_) m_.unlock();
    }
    UniqueLock(const UniqueLock&) = delete;
    UniqueLock& operator=(const UniqueLock&) = delete;
    void unlock() TB_RELEASE() {
        m_.unlock();
        held_ = false;
    }
    void lock() TB_ACQUIRE() {
        m_.lock();
        held_ = true;
    }

private:
    Mutex& m_;
    bool held_ = true;
};

// A condition to wait for under a Mutex (the analysis sees the mutex held
// before and after the wait, as it is).
class Condition {
public:
    void notify_all() { cv_.notify_all(); }
    void notify_one() { cv_.notify_one(); }
    // The predicate runs with `m` held (the analysis cannot see into it here:
    // mark a lambda that reads guarded members TB_REQUIRES too).
    template <class Duration, class Pred>
    bool wait_for(Mutex& m, const Duration& d, Pred&& done) TB_REQUIRES(m) TB_NO_ANALYSIS {
        Adopted a{m};
        return cv_.wait_for(a, d, std::forward<Pred>(done));
    }
    template <class Duration>
    void wait_for(Mutex& m, const Duration& d) TB_REQUIRES(m) {
        Adopted a{m};
        cv_.wait_for(a, d);
    }
    template <class Pred>
    void wait(Mutex& m, Pred&& done) TB_REQUIRES(m) TB_NO_ANALYSIS {
        Adopted a{m};
        cv_.wait(a, std::forward<Pred>(done));
    }

private:
    // The held mutex as a BasicLockable the wait unlocks and locks again.
    struct Adopted {
        Mutex& m;
        void lock() TB_NO_ANALYSIS { m.lock(); }
        void unlock() TB_NO_ANALYSIS { m.unlock(); }
    };
    std::condition_variable_any cv_;
};

}  // namespace tiltbench::core
