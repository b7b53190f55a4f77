// Following a run from tiltbenchd's event stream: the progress bar, the
// operator prompts with their live reading, and the keys that answer them.
#include <poll.h>
#include <signal.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <optional>
#include <thread>

#include "client.hpp"
#include "tiltbench/daemon/analysis.hpp"

namespace tiltbench::daemon::remote {
namespace {

using Steady = std::chrono::steady_clock;

// Set by SIGINT while a terminal follows a run (a signal handler can only set a flag).
volatile std::sig_atomic_t g_interrupted = 0;
extern "C" void on_sigint(int) { g_interrupted = 1; }

// The terminal's keys, one at a time, while following: no echo, no line
// buffering; Ctrl-C stays a signal and is turned into a question. The
// terminal is restored however the follow ends.
class Keys {
public:
    explicit Keys(bool enable) {
        if (!enable || tcgetattr(STDIN_FILENO, &saved_) != 0) return;
        termios raw = saved_;
        raw.c_lflag &= static_cast<tcflag_t>(~(ICANON | ECHO));
        raw.c_cc[VMIN] = 0;
        raw.c_cc[VTIME] = 0;
        if (tcsetattr(STDIN_FILENO, TCSANOW, &raw) != 0) return;
        struct sigaction sa {};
        sa.sa_handler = on_sigint;
        sigemptyset(&sa.sa_mask);
        // A Ctrl-C that lands in an HTTP call must not fail it (EINTR): the call goes on, and the flag is seen after it.
        // poll() still returns early, which is what asks the question at once.
        sa.sa_flags = SA_RESTART;
        sigaction(SIGINT, &sa, &old_int_);
        g_interrupted = 0;
        active_ = true;
    }
    ~Keys() {
        if (!active_) return;
        tcsetattr(STDIN_FILENO, TCSANOW, &saved_);
        sigaction(SIGINT, &old_int_, nullptr);
    }
    Keys(const Keys&) = delete;
    Keys& operator=(const Keys&) = delete;
    bool active() const { return active_; }
    // The next key within timeout_s, or 0 (also when a signal came).
    int next(double timeout_s) {
        if (!active_) {
            std::this_thread::sleep_for(std::chrono::duration<double>(timeout_s));
            return 0;
        }
        pollfd p{STDIN_FILENO, POLLIN, 0};
        if (poll(&p, 1, static_cast<int>(timeout_s * 1000)) <= 0) return 0;
        unsigned char c = 0;
        return read(STDIN_FILENO, &c, 1) == 1 ? c : 0;
    }

private:
    termios saved_{};
    struct sigaction old_int_ {};
    bool active_ = false;
};

struct Event {
    std::string type;
    json data;
};

// GET /api/v1/events on its own connection and thread; parsed events queue up
// for the follower. Reconnects when the stream drops.
class EventStream {
public:
    // `after`: replay the daemon's backlog after that event id (-1: from now on).
    EventStream(const std::string& url, long long after) : cli_(url), last_id_(after) {
        cli_.set_connection_timeout(3, 0);
        cli_.set_read_timeout(5, 0);  // the daemon sends a keep-alive every second
        thread_ = std::thread([this] { run(); });
    }
    ~EventStream() {
        stop_ = true;
        cli_.stop();
        cv_.notify_all();
        thread_.join();
    }
    EventStream(const EventStream&) = delete;
    EventStream& operator=(const EventStream&) = delete;
    std::deque<Event> take() {
        std::lock_guard<std::mutex> lock(mu_);
        return std::exchange(queue_, {});
    }

private:
    void run() {
        while (!stop_) {
            std::string buf;
            // On a reconnect too: from the last event seen, so that none falls between.
            httplib::Headers headers;
            if (last_id_ >= 0) headers.emplace("Last-Event-ID", std::to_string(last_id_));
            cli_.Get("/api/v1/events", headers, [&](const char* data, std::size_t n) {
                buf.append(data, n);
                for (std::size_t end; (end = buf.find("\n\n")) != std::string::npos; buf.erase(0, end + 2)) parse(buf.substr(0, end));
                return !stop_.load();
            });
            std::unique_lock<std::mutex> lock(mu_);
            cv_.wait_for(lock, std::chrono::milliseconds(300), [&] { return stop_.load(); });
        }
    }
    void parse(const std::string& block) {
        Event e;
        std::size_t at = 0;
        while (at < block.size()) {
            const std::size_t eol = std::min(block.find('\n', at), block.size());
            const std::string line = block.substr(at, eol - at);
            if (line.rfind("event: ", 0) == 0) e.type = line.substr(7);
            if (line.rfind("data: ", 0) == 0) e.data = json::parse(line.substr(6), nullptr, false);
            if (line.rfind("id: ", 0) == 0) last_id_ = std::atoll(line.c_str() + 4);
            at = eol + 1;
        }
        if (e.type.empty() || e.data.is_discarded()) return;  // keep-alive comments
        std::lock_guard<std::mutex> lock(mu_);
        queue_.push_back(std::move(e));
    }
    httplib::Client cli_;
    long long last_id_;  // the stream thread's own
    std::atomic<bool> stop_{false};
    std::mutex mu_;
    std::condition_variable cv_;
    std::deque<Event> queue_;
    std::thread thread_;
};

struct OpenPrompt {
    long long id = 0;
    std::string text;
    double target_deg = 0, tolerance_deg = 0;
    std::optional<double> angle_deg;
    bool within = false;
};

// From GET /prompts/current or a "prompt" event.
OpenPrompt prompt_of(const json& j) {
    return {j.value("id", 0LL), j.value("text", ""), j.value("target_deg", 0.0), j.value("tolerance_deg", 0.0), std::nullopt, false};
}

// What the follower knows of the run.
struct View {
    std::string state;
    int point = 0, total = 0;
    double target_deg = 0, angle_deg = 0, elapsed_s = 0;
    Steady::time_point elapsed_at = Steady::now();
    std::string reason;
    std::optional<OpenPrompt> prompt;

    // From GET /sweeps/{id} or a progress event of this run.
    void take(const json& j) {
        const json& p = j.contains("progress") ? j["progress"] : j;
        if (j.contains("state")) state = j.value("state", state);
        point = p.value("point", point);
        total = p.value("points_total", total);
        target_deg = p.value("target_deg", target_deg);
        angle_deg = p.value("angle_deg", angle_deg);
        reason = p.value("reason", reason);
        if (p.contains("elapsed_s")) {
            elapsed_s = p.value("elapsed_s", elapsed_s);
            elapsed_at = Steady::now();
        }
    }
    bool active() const { return state == "preflight" || state == "moving" || state == "settling" || state == "sampling" || state == "analysing"; }
    double elapsed_now_s() const {
        return elapsed_s + (active() ? std::chrono::duration<double>(Steady::now() - elapsed_at).count() : 0.0);
    }
};

bool ended(const std::string& s) { return s == "completed" || s == "failed" || s == "aborted" || s == "interrupted"; }

std::string clock_text(double s) {
    char b[32];
    const long t = static_cast<long>(s + 0.5);
    if (t >= 3600) std::snprintf(b, sizeof b, "%ld:%02ld:%02ld", t / 3600, t / 60 % 60, t % 60);
    else std::snprintf(b, sizeof b, "%02ld:%02ld", t / 60, t % 60);
    return b;
}

// The first `columns` characters of UTF-8 text (continuation bytes take no column).
std::string cut_to(const std::string& s, std::size_t columns) {
    std::size_t n = 0, i = 0;
    for (; i < s.size(); ++i) {
        if ((static_cast<unsigned char>(s[i]) & 0xC0) != 0x80 && n++ == columns) break;
    }
    return s.substr(0, i);
}

// The screen: on a terminal one status line redrawn in place, with lines
// for events above it; otherwise plain lines only.
class Screen {
public:
    Screen(std::ostream& out, bool tty) : out_(out), tty_(tty) {}
    void line(const std::string& text) {
        if (tty_) out_ << "\r\x1b[K";
        out_ << text << "\n";
        drawn_.clear();
        if (tty_) {
            out_ << last_;
            drawn_ = last_;
        }
        out_.flush();
    }
    void status(const std::string& text) {
        if (!tty_) return;
        winsize w{};
        const std::size_t cols = ioctl(STDOUT_FILENO, TIOCGWINSZ, &w) == 0 && w.ws_col > 10 ? w.ws_col : 80;
        last_ = cut_to(text, cols - 1);
        if (last_ == drawn_) return;
        out_ << "\r\x1b[K" << last_;
        out_.flush();
        drawn_ = last_;
    }
    void clear() {
        if (tty_ && !drawn_.empty()) out_ << "\r\x1b[K";
        out_.flush();
        last_.clear();
        drawn_.clear();
    }
    bool tty() const { return tty_; }

private:
    std::ostream& out_;
    bool tty_;
    std::string last_, drawn_;
};

std::string deg(double v, const char* fmt = "%+.1f°") {
    char b[32];
    std::snprintf(b, sizeof b, fmt, v);
    return b;
}

std::string bar_text(const View& v, bool keys) {
    char b[320];
    if (v.prompt) {
        const auto& p = *v.prompt;
        std::string now = p.angle_deg ? " — now " + deg(*p.angle_deg, "%+.2f°") + (p.within ? ", hold…" : "") : "";
        std::snprintf(b, sizeof b, "point %d/%d  Tilt to %s%s%s", v.point + 1, v.total, deg(p.target_deg).c_str(), now.c_str(),
                      keys ? "   [Enter: take the point now · a: abort]" : "");
        return b;
    }
    constexpr int kWidth = 16;
    const int filled = v.total > 0 ? v.point * kWidth / v.total : 0;
    const std::string bar = "[" + std::string(static_cast<std::size_t>(filled), '#') + std::string(static_cast<std::size_t>(kWidth - filled), '-') + "]";
    const double el = v.elapsed_now_s();
    std::string left = "";
    if (v.point > 0 && v.total > v.point) left = " (~" + clock_text(el / v.point * (v.total - v.point)) + " left)";
    // "now → target": where the inclinometer is, and where the point is taken.
    std::snprintf(b, sizeof b, "%s %d/%d %s → %s %s %s%s", bar.c_str(), v.point, v.total, deg(v.angle_deg, "%+.2f°").c_str(),
                  deg(v.target_deg).c_str(), v.state.c_str(), clock_text(el).c_str(), left.c_str());
    return b;
}

}  // namespace

namespace {

// One follow of a run: its view, the event stream, the keys and the screen.
struct Follower {
    Client& c;
    const RemoteArgs& a;
    long long id;
    std::ostream& out;
    std::string run_path;
    EventStream events;
    View v;
    Keys keys;
    Screen screen;

    Follower(Client& client, const RemoteArgs& args, long long run_id, std::ostream& o, long long events_after)
        : c(client),
          a(args),
          id(run_id),
          out(o),
          run_path("/api/v1/sweeps/" + std::to_string(run_id)),
          events(client.url(), events_after),  // from before the run started, or from now; then read the state
          keys(args.interactive && !args.json),
          screen(o, args.tty && !args.json) {}

    void say(const std::string& s) {
        if (!a.json) screen.line(s);
    }
    int post(const std::string& path, const json& body) { return c.call("POST", path, json_text(body)).exit; }

    // The run and the prompt waiting, as stored now.
    int begin() {
        const auto r = c.call("GET", run_path);
        if (r.exit != kRemoteOk) return r.exit;
        v.take(r.body);
        const auto p = c.call("GET", "/api/v1/prompts/current", "", true);
        if (p.exit == kRemoteOk && p.body.is_object()) v.prompt = prompt_of(p.body);
        if (v.prompt) say("prompt " + std::to_string(v.prompt->id) + ": " + v.prompt->text);
        if (keys.active()) say("keys: Enter takes the point at a prompt, a aborts the run, r resumes a paused one, Ctrl-C asks");
        return kRemoteOk;
    }

    // Lines for what changed: a committed point (plain output; the bar shows it
    // on a terminal) and the states that matter (not moving/settling/sampling).
    void update(const json& j) {
        const int before = v.point;
        const std::string was = v.state;
        v.take(j);
        if (!screen.tty() && v.point != before) {
            char b[200];
            std::snprintf(b, sizeof b, "point %d of %d: target %+.2f deg, angle %+.3f deg, %s elapsed", v.point, v.total,
                          v.target_deg, v.angle_deg, clock_text(v.elapsed_now_s()).c_str());
            say(b);
        }
        if (v.state == was) return;
        if (v.state == "paused") say("paused: " + v.reason + (keys.active() ? "  (r resumes, a aborts)" : ""));
        else if (v.state == "aborting") say("aborting (" + v.reason + ")");
        else if (was == "paused" || v.state == "analysing" || ended(v.state)) say(v.state);
    }

    // The events come in; whether the run's end was among them.
    bool take_events() {
        bool end = false;
        for (auto& e : events.take()) {
            if (e.type == "progress" && e.data.value("run_id", 0LL) == id) {
                update(e.data);
                end = end || ended(e.data.value("state", ""));
            } else if (e.type == "prompt") {
                // Already shown: the prompt waiting when following began, replayed by the stream.
                const bool shown = v.prompt && v.prompt->id == e.data.value("id", 0LL);
                v.prompt = prompt_of(e.data);
                if (!shown)
                    say("prompt " + std::to_string(v.prompt->id) + ": " + v.prompt->text +
                        (keys.active() ? "" : " (`tiltbench prompt done " + std::to_string(v.prompt->id) + "` takes the point now)"));
            } else if (e.type == "prompt_reading" && v.prompt && e.data.value("id", 0LL) == v.prompt->id) {
                v.prompt->angle_deg = e.data.value("angle_deg", 0.0);
                v.prompt->within = e.data.value("within_tolerance", false);
            } else if (e.type == "prompt_closed" && v.prompt && e.data.value("id", 0LL) == v.prompt->id) {
                say("prompt " + std::to_string(v.prompt->id) + ": " + e.data.value("outcome", ""));
                v.prompt.reset();
            }
        }
        return end;
    }

    // Ctrl-C asks what to do; kRemoteDetached when the answer is to detach.
    std::optional<int> interrupted() {
        g_interrupted = 0;
        screen.clear();
        out << "Ctrl-C: abort the run (a), detach and leave it running (d), or go on following (Enter)? " << std::flush;
        int answer = 0;
        while (!answer && !g_interrupted) answer = keys.next(0.2);
        out << "\n";
        if (g_interrupted || answer == 'd' || answer == 'D') {  // a second Ctrl-C: detach, the safe choice
            g_interrupted = 0;
            out << "detached: run " << id << " goes on; `tiltbench sweep follow " << id << "` shows it again\n";
            return kRemoteDetached;
        }
        if (answer == 'a' || answer == 'A') {
            say("aborting run " + std::to_string(id));
            post(run_path + "/abort", json::object());
        }
        return std::nullopt;
    }

    void key(int k) {
        if ((k == '\n' || k == '\r') && v.prompt) {
            post("/api/v1/prompts/" + std::to_string(v.prompt->id), {{"action", "done"}});
        } else if (k == 'a' || k == 'A') {
            say("aborting run " + std::to_string(id));
            post(run_path + "/abort", json::object());
        } else if ((k == 'r' || k == 'R') && v.state == "paused") {
            say("resuming run " + std::to_string(id));
            post(run_path + "/resume", json::object());
        }
    }

    // Replaying from before the start: a run may have ended before the first
    // read of it (a quick run in virtual time), and its points are still to
    // come from the stream. The end is taken from the stream then, or, should
    // the stream not deliver it, from the stored state a few seconds on.
    int follow(bool end_streamed) {
        auto last_sync = Steady::now();
        std::optional<Steady::time_point> ended_since;
        for (;;) {
            if (ended(v.state) && !ended_since) ended_since = Steady::now();
            const bool done = ended(v.state) && (end_streamed || Steady::now() - *ended_since > std::chrono::seconds(3));
            // A paused run ends a follow that cannot answer; a terminal can resume it.
            if (done || (v.state == "paused" && !keys.active())) return kRemoteOk;
            end_streamed = take_events() || end_streamed;
            // Once a second, the run as stored: events may have been missed (or the stream dropped).
            if (Steady::now() - last_sync > std::chrono::seconds(1)) {
                const auto r = c.call("GET", run_path);
                if (r.exit != kRemoteOk) {
                    screen.clear();
                    return r.exit;
                }
                update(r.body);
                last_sync = Steady::now();
            }
            if (!a.json) screen.status(bar_text(v, keys.active()));
            const int k = keys.next(0.1);
            if (g_interrupted) {
                if (const auto exit = interrupted()) return *exit;
                continue;
            }
            key(k);
        }
    }

    // The run as it ended (or paused): printed, and the exit it means.
    int finish() {
        screen.clear();
        const auto r = c.call("GET", run_path);
        if (r.exit != kRemoteOk) return r.exit;
        if (a.json) {
            out << json_text(r.body, 2) << "\n";
        } else {
            const auto& p = r.body.contains("progress") ? r.body["progress"] : json::object();
            if (!p.value("reason", "").empty()) out << "reason: " << p.value("reason", "") << "\n";
            print_run(r.body, out);
            if (v.state == "paused") out << "resume it with `tiltbench sweep resume " << id << "`\n";
        }
        return r.body.value("state", "") == "completed" ? kRemoteOk : kRemoteRunEnded;
    }
};

}  // namespace

int follow_run(Client& c, const RemoteArgs& a, long long id, std::ostream& out, long long events_after) {
    Follower f(c, a, id, out, events_after);
    if (const int exit = f.begin(); exit != kRemoteOk) return exit;
    if (const int exit = f.follow(events_after < 0); exit != kRemoteOk) return exit;
    return f.finish();
}

}  // namespace tiltbench::daemon::remote
