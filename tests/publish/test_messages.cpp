// The events and their messages on a real SQLite file (issue 33): written by
// the transaction that commits what they tell of, in commit order, each with
// its own delivery id, append-only; a message is the same bytes composed
// now or after later records (signatures, determinations, a resumed sweep),
// and validates against docs/schema.
#include <gtest/gtest.h>
#include <httplib.h>

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <mutex>
#include <set>
#include <thread>

#include "raw_db.hpp"
#include "temp_dir.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/publish/message.hpp"
#include "tiltbench/publish/publisher.hpp"
#include "tiltbench/publish/webhook.hpp"

using namespace tiltbench;
using nlohmann::json;
using testing_support::RawDb;
using testing_support::TempDir;

namespace {

struct Bench {
    TempDir dir{"tiltbench-events"};
    db::Store s = db::Store::open((dir / "t.db").string());
    std::int64_t station = s.ensure_station("bench-a"), lot = s.ensure_lot("L1", "MA-100");
    publish::Site site{"bench-a", "http://bench-a.lab:8470"};

    struct Run {
        std::int64_t id = 0;
        std::vector<std::int64_t> sweeps, devices;
    };
    Run begin(int devices, int k) {
        db::RunInfo info;
        info.station_id = station;
        info.lot_id = lot;
        info.part_number = "MA-100";
        info.operator_name = "alice";
        info.profile = "quick";
        info.software_version = "test";
        Run r;
        r.id = s.begin_run(info);
        for (int d = 0; d < devices; ++d) {
            r.devices.push_back(s.ensure_device("S" + std::to_string(k) + "-" + std::to_string(d), "MA-100"));
            r.sweeps.push_back(s.begin_sweep({r.id, r.devices.back(), "ch" + std::to_string(d), 0, std::nullopt, ""}));
            s.add_points({{r.sweeps.back(), 0, -90.0, -90.0, 0.001, 1.9, 0.0001, 8, ""}});
        }
        return r;
    }
    db::Determination determination(const Run& r, int d, double value) {
        db::Determination det;
        det.device_id = r.devices[static_cast<std::size_t>(d)];
        det.lot_id = lot;
        det.part_number = "MA-100";
        det.state = std::abs(value) <= 1 ? db::DeterminationState::pass : db::DeterminationState::fail;
        det.value_deg = value;
        det.u_deg = 0.05;
        det.expanded_u_deg = 0.1;
        det.k = 2;
        det.limit_deg = 1.0;
        det.estimator = "sine_fit";
        det.sweep_ids = {r.sweeps[static_cast<std::size_t>(d)]};
        det.sweep_id = r.sweeps[static_cast<std::size_t>(d)];
        det.run_id = r.id;
        return det;
    }
    // The run completed with its determinations in one transaction, as the engine does.
    void complete(const Run& r, const std::vector<double>& values) {
        std::vector<db::Store::SweepCompletion> c;
        std::vector<db::Determination> dets;
        for (std::size_t d = 0; d < r.sweeps.size(); ++d) {
            c.push_back({r.sweeps[d], {}, std::nullopt});
            dets.push_back(determination(r, static_cast<int>(d), values[d]));
        }
        s.complete_sweeps(c, std::nullopt, "", dets);
    }
    std::int64_t sign(const std::string& kind, const std::string& key, db::SignatureMeaning m) {
        db::SignatureRow g;
        g.record_kind = kind;
        g.record_key = key;
        g.user_name = "emil";
        g.printed_name = "Emil Example";
        g.role = "engineer";
        g.meaning = m;
        g.record_sha256 = std::string(64, 'a');
        return s.add_signature(g);
    }
    json message(const db::EventRow& e) { return json::parse(publish::compose(s, e, site)); }
};

}  // namespace

TEST(Events, EachCommitWritesItsEventsInOrderARunsEndAfterItsDeterminations) {
    Bench b;
    const auto r = b.begin(2, 0);
    b.complete(r, {0.4, 1.5});
    b.sign("determination", "1", db::SignatureMeaning::approved);
    b.s.issue_certificate(1, "bench-a", "emil");
    b.sign("lot", "L1", db::SignatureMeaning::reviewed);  // a review of a lot is no release
    b.sign("lot", "L1", db::SignatureMeaning::approved);
    b.s.add_fault_event(r.id, json{{"state", "paused"}, {"reason", "the inclinometer did not answer"}}.dump());
    const auto events = b.s.events_after(0, 100);
    std::vector<std::string> kinds;
    std::set<std::string> ids;
    for (const auto& e : events) {
        kinds.push_back(db::to_string(e.kind));
        EXPECT_TRUE(ids.insert(e.delivery_id).second) << e.delivery_id;
        EXPECT_EQ(e.delivery_id.size(), 32u);
    }
    EXPECT_EQ(kinds, (std::vector<std::string>{"determination", "determination", "run_end", "signature", "certificate", "signature",
                                               "signature", "lot_release", "fault"}));
    for (std::size_t i = 1; i < events.size(); ++i) EXPECT_GT(events[i].seq, events[i - 1].seq);
    EXPECT_EQ(b.s.latest_event_seq(), events.back().seq);
    // Append-only, as the records.
    RawDb raw((b.dir / "t.db").string());
    EXPECT_NE(raw.exec("UPDATE events SET kind = 'fault' WHERE seq = 1"), SQLITE_OK);
    EXPECT_NE(raw.error().find("events are append-only"), std::string::npos) << raw.error();
    EXPECT_NE(raw.exec("DELETE FROM events"), SQLITE_OK);
    EXPECT_EQ(raw.value("SELECT COUNT(*) FROM events"), std::to_string(events.size()));
}

TEST(Events, AMessageIsTheSameBytesComposedLaterAndValidates) {
    Bench b;
    auto r = b.begin(2, 0);
    b.complete(r, {0.4, 0.2});
    b.sign("lot", "L1", db::SignatureMeaning::approved);
    const auto before = b.s.events_after(0, 100);
    std::vector<std::string> first;
    for (const auto& e : before) first.push_back(publish::compose(b.s, e, b.site));
    // Later records: a signature and a certificate of determination 1, a new determination of S0-1 in the lot.
    b.sign("determination", "1", db::SignatureMeaning::approved);
    b.s.issue_certificate(1, "bench-a", "emil");
    const auto r2 = b.begin(0, 1);
    (void)r2;
    auto again = b.determination(r, 1, 1.7);
    b.s.add_determination(again);
    for (std::size_t i = 0; i < before.size(); ++i) EXPECT_EQ(publish::compose(b.s, before[i], b.site), first[i]) << "event " << before[i].seq;

    const auto det = json::parse(first[0]);
    EXPECT_EQ(det["event"], "determination");
    EXPECT_EQ(det["data"]["serial"], "S0-0");
    EXPECT_EQ(det["data"]["signatures"].size(), 0u) << "signed after the event: not in its message";
    EXPECT_TRUE(det["data"]["certificate"]["number"].is_null());
    EXPECT_EQ(det["data"]["certificate"]["url"], "http://bench-a.lab:8470/api/v1/devices/S0-0/certificate?sweep=1");
    const auto release = json::parse(first[4]);  // after the lot's signature event
    ASSERT_EQ(release["event"], "lot_release");
    ASSERT_EQ(release["data"]["members"].size(), 2u);
    EXPECT_EQ(release["data"]["members"][1]["value_deg"], 0.2) << "the members as signed, not the later determination";
    EXPECT_EQ(release["data"]["counts"]["pass"], 2);
    // The later events carry what was there at theirs: the signature's determination shows it signed.
    const auto later = b.s.events_after(before.back().seq, 100);
    ASSERT_EQ(later.size(), 3u);
    const auto sig = b.message(later[0]);
    EXPECT_EQ(sig["data"]["determination"]["signatures"].size(), 1u);
    EXPECT_TRUE(sig["data"]["determination"]["certificate"]["number"].is_null());
    const auto cert = b.message(later[1]);
    EXPECT_EQ(cert["data"]["number"], "bench-a-C000001");

    std::ofstream out(b.dir / "m.jsonl");
    for (const auto& e : b.s.events_after(0, 100)) out << publish::compose(b.s, e, b.site) << "\n";
    out.close();
    const std::string cmd = std::string("python3 ") + TILTBENCH_SOURCE_DIR + "/tools/validate-events " + (b.dir / "m.jsonl").string() +
                            " > " + (b.dir / "v.out").string() + " 2>&1";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << std::ifstream(b.dir / "v.out").rdbuf();
}

TEST(Events, ARunsEndKeepsItsSweepsAsTheyWereAndAResumeEndsItAgain) {
    Bench b;
    const auto r = b.begin(1, 0);
    { auto reopened = db::Store::open((b.dir / "t.db").string()); }  // the service restarted: the sweep interrupted
    auto events = b.s.events_after(0, 10);
    ASSERT_EQ(events.size(), 1u);
    const auto interrupted = publish::compose(b.s, events[0], b.site);
    EXPECT_EQ(json::parse(interrupted)["data"]["state"], "interrupted");
    b.s.resume_sweep(r.sweeps[0]);
    b.s.add_points({{r.sweeps[0], 1, -89.0, -89.0, 0.001, 1.9, 0.0001, 8, ""}});
    b.complete(r, {0.3});
    events = b.s.events_after(0, 10);
    ASSERT_EQ(events.size(), 3u);  // the interrupted end, the determination, the completed end
    EXPECT_EQ(publish::compose(b.s, events[0], b.site), interrupted) << "the first end as it was";
    const auto done = json::parse(publish::compose(b.s, events[2], b.site));
    EXPECT_EQ(done["data"]["state"], "completed");
    EXPECT_EQ(done["data"]["sweeps"][0]["points"], 2);
    EXPECT_EQ(json::parse(interrupted)["data"]["sweeps"][0]["points"], 1);
}

TEST(Events, APublishersPlaceMovesForwardOnlyAndDeadLettersAreKept) {
    Bench b;
    const auto r = b.begin(3, 0);
    b.complete(r, {0.1, 0.2, 0.3});
    EXPECT_EQ(b.s.publish_backlog("mes").events, 4);
    b.s.set_publish_cursor("mes", 2, 2);
    b.s.set_publish_cursor("mes", 1, 0);  // never back
    EXPECT_EQ(b.s.publish_cursor("mes").delivered_seq, 2);
    EXPECT_EQ(b.s.publish_cursor("mes").delivered, 2);
    EXPECT_EQ(b.s.publish_backlog("mes").events, 2);
    EXPECT_EQ(b.s.publish_backlog("lims").events, 4) << "another publisher has its own place";
    const auto third = b.s.events_after(2, 1).at(0);
    b.s.park_dead_letter("mes", third, 7, "HTTP 422");
    EXPECT_EQ(b.s.publish_cursor("mes").delivered_seq, 3);
    ASSERT_EQ(b.s.dead_letters("mes").size(), 1u);
    EXPECT_EQ(b.s.dead_letters("mes")[0].attempts, 7);
    EXPECT_TRUE(b.s.dead_letters("mes", true).empty());
    EXPECT_EQ(b.s.retry_dead_letters("mes"), 1);
    EXPECT_EQ(b.s.dead_letters("mes", true).size(), 1u);
    b.s.dead_letter_failed("mes", third.seq, 1, "HTTP 500");
    EXPECT_EQ(b.s.dead_letters("mes")[0].attempts, 8);
    EXPECT_FALSE(b.s.dead_letters("mes")[0].retry);
    b.s.dead_letter_delivered("mes", third.seq);
    EXPECT_EQ(b.s.dead_letter_count("mes"), 0);
    EXPECT_EQ(b.s.publish_cursor("mes").delivered, 3);
}

// The signature header: the published recipe (README), against the value
// Python's hmac module gives for it (hmac.new(key, b"1798128000." + body, sha256)).
TEST(Events, TheWebhookSignatureIsHmacSha256OfTimestampDotBody) {
    EXPECT_EQ(publish::webhook_signature("mes-shared-secret", "1798128000", R"({"event":"determination"})"),
              "sha256=ce0b1bbb09b851a9320160382f81df192335348d5c90820a98c78c6d52556733");
    EXPECT_EQ(publish::webhook_url_problem("ftp://x/y"), "must be http:// or https://, not ftp://");
    EXPECT_EQ(publish::webhook_url_problem("https://mes.lab/hook"), "");
}

// While a run sweeps (in_run), a backlog drains at max_events_per_s_in_run,
// not at the idle pace: of 27 events at 20/s to a real webhook receiver the
// last arrives at least 26/20 s after the start (a lower bound only: a
// loaded machine only lengthens it). Told the run is over, it goes on at the idle pace and delivers the rest.
TEST(Publisher, WhileARunSweepsItKeepsToTheRunsPace) {
    Bench b;
    for (int k = 0; k < 3; ++k) b.complete(b.begin(8, k), std::vector<double>(8, 0.2));
    ASSERT_EQ(b.s.latest_event_seq(), 27);
    std::ofstream(b.dir / "secret") << "s\n";
    httplib::Server receiver;
    std::mutex mu;
    std::vector<std::chrono::steady_clock::time_point> arrived;
    receiver.Post("/hook", [&](const httplib::Request&, httplib::Response& res) {
        std::lock_guard<std::mutex> lock(mu);
        arrived.push_back(std::chrono::steady_clock::now());
        res.set_content("{}", "application/json");
    });
    const int port = receiver.bind_to_any_port("127.0.0.1");
    std::thread serving([&] { receiver.listen_after_bind(); });
    publish::PublisherSettings ps;
    ps.name = "mes";
    ps.database_path = (b.dir / "t.db").string();
    ps.site = b.site;
    ps.idle_s = 0.02;
    ps.max_events_per_s = 0;  // idle: as fast as the receiver takes them
    ps.max_events_per_s_in_run = 20;
    publish::WebhookSettings ws;
    ws.url = "http://127.0.0.1:" + std::to_string(port) + "/hook";
    ws.secret_file = (b.dir / "secret").string();
    const auto count = [&] {
        std::lock_guard<std::mutex> lock(mu);
        return arrived.size();
    };
    const auto wait_for = [&](std::size_t n) {
        for (int i = 0; i < 3000 && count() < n; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        return count();
    };
    {
        publish::Publisher pub(ps, publish::make_webhook(ws));
        pub.in_run(true);
        const auto started = std::chrono::steady_clock::now();  // no send before it: the 27th at least 26/20 s after
        pub.start();
        ASSERT_EQ(wait_for(27), 27u);
        {
            std::lock_guard<std::mutex> lock(mu);
            EXPECT_GE(std::chrono::duration<double>(arrived.back() - started).count(), 26.0 / 20)
                << "27 events at 20/s while a run sweeps";
        }
        pub.in_run(false);
        b.complete(b.begin(8, 9), std::vector<double>(8, 0.3));
        pub.wake();
        EXPECT_EQ(wait_for(36), 36u);
    }
    EXPECT_EQ(b.s.publish_cursor("mes").delivered, 36) << "its place is written at a stop";
    receiver.stop();
    serving.join();
}
