#include "config_changes.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "tiltbench/config/config.hpp"
#include "tiltbench/core/file_text.hpp"
#include "tiltbench/daemon/analysis.hpp"

namespace tiltbench::daemon::config_changes {

using nlohmann::json;
using http::error;
using http::json_reply;

namespace {

// The changes as written, or {} when there are none yet; a file that is no JSON object is an error.
bool read_changes(const std::string& file, json& out, std::string& why) {
    out = json::object();
    if (!std::filesystem::exists(file)) return true;
    const auto f = core::read_text_file(file);
    if (!f.ok) {
        why = f.error;
        return false;
    }
    out = json::parse(f.text, nullptr, false);
    if (!out.is_object()) {
        why = file + " is not a JSON object: mend or remove it by hand (the service started before it was changed)";
        return false;
    }
    return true;
}

// `text` into `file` whole or not at all: written to file.new, flushed to disk, renamed over it.
bool write_atomically(const std::string& file, const std::string& text, std::string& why) {
    const std::string part = file + ".new";
    const int fd = ::open(part.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0640);
    if (fd < 0) {
        why = "cannot write " + part + ": " + std::strerror(errno);
        return false;
    }
    std::size_t done = 0;
    while (done < text.size()) {
        const auto n = ::write(fd, text.data() + done, text.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            why = "cannot write " + part + ": " + std::strerror(errno);
            ::close(fd);
            ::unlink(part.c_str());
            return false;
        }
        done += static_cast<std::size_t>(n);
    }
    const bool synced = ::fsync(fd) == 0;
    const int saved = errno;
    ::close(fd);
    if (!synced || std::rename(part.c_str(), file.c_str()) != 0) {
        why = "cannot put " + file + " in place: " + std::strerror(synced ? errno : saved);
        ::unlink(part.c_str());
        return false;
    }
    return true;
}

const char* kind_word(config::ChangeKind k) {
    switch (k) {
        case config::ChangeKind::part: return "part";
        case config::ChangeKind::profile: return "profile";
        case config::ChangeKind::instrument: return "instrument";
        case config::ChangeKind::laboratory: return "laboratory";
        case config::ChangeKind::station: return "station";
    }
    return "?";
}

}  // namespace

http::Response show(const Api::ConfigChanges* where, const config::Station& running) {
    json changes = json::object();
    std::string why;
    if (where && !read_changes(where->file, changes, why)) return error(409, "conflict", why);
    return json_reply(200, {{"changes_file", where ? json(where->file) : json(nullptr)},
                            {"changes", changes},
                            {"effective", running.effective}});
}

http::Response put(const Api::ConfigChanges* where, config::ChangeKind kind, const std::string& key, const http::Request& rq,
                   const std::string& busy) {
    if (!where)
        return error(409, "conflict", "tiltbenchd runs on the embedded default config: there is no config file to change "
                                      "(start it with --config FILE, or install /etc/tiltbench/tiltbench.json)");
    if (!busy.empty()) return error(409, "busy", "the config changes between runs: " + busy);
    const auto value = json::parse(rq.body, nullptr, false);
    if (value.is_discarded()) return error(400, "bad_request", "the body is not valid JSON");
    json current;
    std::string why;
    if (!read_changes(where->file, current, why)) return error(409, "conflict", why);
    const auto next = config::with_change(current, kind, key, value, why);
    if (!why.empty()) return error(400, "bad_request", why);
    const auto problems = where->errors_with(next);
    if (!problems.empty()) {
        std::string all;
        for (const auto& p : problems) all += (all.empty() ? "" : "; ") + p;
        auto res = error(400, "config_invalid", "the station's config with this " + std::string(kind_word(kind)) +
                                                    " change is not valid, nothing is changed: " + all);
        return res;
    }
    if (!write_atomically(where->file, json_text(next, 2) + "\n", why)) return error(503, "storage_unavailable", why);
    auto res = json_reply(200, {{"changed", kind_word(kind)},
                                {"key", key.empty() ? json(nullptr) : json(key)},
                                {"changes_file", where->file},
                                {"changes", next},
                                {"reload", "the station reloads its config now (its API answers again within seconds)"}});
    // Once the client has the answer: the service's own reload (SIGHUP), as `systemctl reload tiltbenchd` does.
    res.written = [] { ::kill(::getpid(), SIGHUP); };
    return res;
}

}  // namespace tiltbench::daemon::config_changes
