// Test helper: a real full disk. A tmpfs of `bytes` of its own, mounted in
// a private mount namespace of the test process (so it is gone with the
// process, whatever happens, and no other process sees it; a daemon the test
// starts inherits it), filled to the last byte by fill() and given room
// again by free_up(). Needs root (CAP_SYS_ADMIN): `why_not()` says why it
// could not be made, and the test skips with that.
#pragma once

#include <errno.h>
#include <fcntl.h>
#include <sched.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "temp_dir.hpp"

namespace tiltbench::testing_support {

class SmallDisk {
public:
    explicit SmallDisk(unsigned long long bytes) : dir_("tiltbench-small-disk") {
        if (::unshare(CLONE_NEWNS) != 0) {
            why_ = std::string("unshare(CLONE_NEWNS): ") + std::strerror(errno) + " (a full disk needs root)";
            return;
        }
        if (::mount("none", "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0) {
            why_ = std::string("make / private: ") + std::strerror(errno);
            return;
        }
        const std::string opts = "size=" + std::to_string(bytes);
        if (::mount("tmpfs", dir_.str().c_str(), "tmpfs", MS_NOSUID | MS_NODEV, opts.c_str()) != 0) {
            why_ = std::string("mount a tmpfs: ") + std::strerror(errno);
            return;
        }
        mounted_ = true;
    }
    ~SmallDisk() {
        if (mounted_) ::umount2(dir_.str().c_str(), MNT_DETACH);
    }
    SmallDisk(const SmallDisk&) = delete;
    SmallDisk& operator=(const SmallDisk&) = delete;

    const std::string& why_not() const { return why_; }
    explicit operator bool() const { return mounted_; }
    const std::filesystem::path& path() const { return dir_.path(); }
    std::filesystem::path operator/(const std::string& name) const { return dir_ / name; }

    // Writes a ballast file until the disk takes no more: 0 bytes free.
    void fill() {
        const int fd = ::open((dir_ / "ballast").c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0600);
        if (fd < 0) return;
        const std::vector<char> block(4096, 0);
        while (::write(fd, block.data(), block.size()) > 0) {
        }
        ::close(fd);
    }
    void free_up() {
        std::error_code ec;
        std::filesystem::remove(dir_ / "ballast", ec);
    }
    unsigned long long free_bytes() const {
        struct statvfs s {};
        if (::statvfs(dir_.str().c_str(), &s) != 0) return 0;
        return static_cast<unsigned long long>(s.f_bavail) * s.f_frsize;
    }

private:
    TempDir dir_;
    bool mounted_ = false;
    std::string why_;
};

}  // namespace tiltbench::testing_support
