// The SQLite store for lot tracking: every raw point, every estimate, the
// verdict, device history and lot statistics. Knows nothing of drivers or
// HTTP; speaks plain types. Prepared statements only: inputs are data, never
// SQL.
//
// Durability: WAL, foreign keys, a busy timeout. Each add_points() is one
// transaction (a crash loses at most the point in progress); estimates and
// verdict are committed together by complete_sweep(); on open, sweeps left
// running become interrupted, resumable from their last committed point.
#pragma once


#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/db/chain.hpp"
#include "tiltbench/db/events.hpp"
#include "tiltbench/db/records.hpp"
#include "tiltbench/db/users.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace tiltbench::db {

class Store : public Records {
public:
    static Store open(const std::string& path, const OpenOptions& options = {});
    Store(Store&&) noexcept;
    Store& operator=(Store&&) noexcept;
    ~Store();

    int schema_version() const;
    // Sweeps found running at open (now interrupted).
    const std::vector<std::int64_t>& interrupted_at_open() const { return interrupted_; }

    std::int64_t ensure_station(const std::string& name);
    std::int64_t ensure_fixture(std::int64_t station_id, const std::string& name);
    std::int64_t ensure_lot(const std::string& name, const std::string& part_number);
    // A device is its serial (and the part number it was first seen as); its
    // lot is each run's, never the device's.
    std::int64_t ensure_device(const std::string& serial, const std::string& part_number, const std::string& notes = "");

    std::optional<std::int64_t> device_id(const std::string& serial);
    std::int64_t lot_id(const std::string& lot);  // NotFound when there is none

    std::int64_t begin_run(const RunInfo& run);
    std::int64_t begin_sweep(const SweepInfo& sweep);
    // One point of every device of a run, in one transaction.
    void add_points(const std::vector<PointRow>& points);
    int last_point_seq(std::int64_t sweep_id);  // -1: none yet
    std::vector<PointRow> points(std::int64_t sweep_id) override;
    // Estimates and verdict of one sweep in one transaction, status
    // completed. On failure nothing of it is kept, the sweep's status is left
    // as it was and the error is thrown: the same call may be repeated
    // (analysis is idempotent).
    void complete_sweep(std::int64_t sweep_id, const std::vector<EstimateRow>& estimates,
                        const std::optional<Verdict>& verdict, const std::string& finished_utc = "");
    // The sweeps of one run and (for a reversal pair) its one fixture offset,
    // all in one transaction, the same way. The offset becomes the fixture's
    // current one only when the pair is consistent (or untested).
    struct SweepCompletion {
        std::int64_t sweep_id = 0;
        std::vector<EstimateRow> estimates;
        std::optional<Verdict> verdict;
    };
    // The determinations the run's analysis made go in the same transaction.
    void complete_sweeps(const std::vector<SweepCompletion>& sweeps, const std::optional<FixtureOffset>& pair_offset,
                         const std::string& finished_utc = "", const std::vector<Determination>& determinations = {});
    // One determination (its device, lot, run and sweeps must exist); it
    // supersedes the device's latest one in the lot. Its id.
    std::int64_t add_determination(const Determination& d);
    Determination determination(std::int64_t id);  // NotFound
    // A device's determinations, newest first (NotFound: no device).
    std::vector<Determination> device_determinations(const std::string& serial, std::int64_t limit = 200) override;
    std::vector<Determination> open_determinations(const std::vector<DeterminationState>& states, bool unsigned_only,
                                                   std::int64_t limit) override;
    std::vector<Determination> run_determinations(std::int64_t run_id);  // made by that run's analysis, in id order
    // The device's latest in the lot, if any; the latest decided (pass or
    // fail) one anywhere, the retest check's reference.
    std::optional<Determination> latest_determination(std::int64_t device_id, std::int64_t lot_id);
    std::optional<Determination> latest_decided(std::int64_t device_id, Quantity q);
    // The determination that supersedes `id`, if one does.
    std::optional<std::int64_t> superseded_by(std::int64_t id);
    void set_status(std::int64_t sweep_id, SweepStatus status, const std::string& reason = "",
                    const std::string& when_utc = "");
    // An interrupted sweep runs again from its last committed point.
    void resume_sweep(std::int64_t sweep_id);
    SweepRow sweep(std::int64_t sweep_id);
    std::vector<SweepRow> sweeps_of_run(std::int64_t run_id) override;
    // Every sweep in that status, oldest first (start-up finds the runs to finish).
    std::vector<SweepRow> sweeps_with_status(SweepStatus status);
    // With each estimator's full result JSON (history leaves it out).
    std::vector<EstimateRow> estimates(std::int64_t sweep_id) { return estimates_of(sweep_id, true); }
    // The sweep's verdict, if it was judged.
    std::optional<Verdict> verdict(std::int64_t sweep_id);

    // One measured offset (its fixture_id; measured_utc empty: now); its id.
    std::int64_t record_fixture_offset(const FixtureOffset& offset);

    // Every zero offset measured on a fixture, oldest first: its drift.
    std::vector<FixtureOffset> fixture_offsets(std::int64_t fixture_id);
    // The fixture's current offset: the latest from a pair that was not
    // found inconsistent. None: never measured.
    std::optional<FixtureOffset> current_fixture_offset(std::int64_t fixture_id);
    // The fixture of that name at that station, if it was ever used.
    std::optional<std::int64_t> find_fixture(const std::string& station, const std::string& name);

    // Campaigns: the record of one, each run it begins, its one end (state
    // completed, aborted or failed). A second end, or a step already taken,
    // is refused (StoreError).
    std::int64_t create_campaign(std::int64_t station_id, const std::vector<int>& orientations_deg,
                                 const std::string& request_json);
    void add_campaign_run(std::int64_t campaign_id, int step, std::int64_t run_id);
    void end_campaign(std::int64_t campaign_id, const std::string& state, const std::string& reason);
    CampaignRow campaign(std::int64_t campaign_id);  // NotFound
    std::vector<CampaignRow> campaigns(std::int64_t limit = 50);  // newest first
    std::optional<std::int64_t> campaign_of_run(std::int64_t run_id);

    // ---- queries (db/src/queries.cpp) ----
    RunRow run(std::int64_t run_id) override;
    std::vector<RunSummary> runs(const RunFilter& filter = {}) override;
    // The Records reads made of the ones here, each in one read transaction (db/src/records.cpp).
    void snapshot(const std::string& what, const std::function<void()>& read) override { read_transaction(what, read); }
    RunRecord run_record(std::int64_t run_id) override;
    RunPoints run_points(std::int64_t run_id) override;
    DeviceSweep device_sweep(const std::string& serial, std::int64_t sweep_id = 0) override;
    DeterminationRecord determination_record(std::int64_t id) override;
    // Serials from `prefix` on, after `after` (the cursor), in order.
    std::vector<DeviceSummary> devices(const std::string& prefix = "", const std::string& after = "", std::int64_t limit = 50) override;
    std::vector<HistoryEntry> device_history(const std::string& serial, const Page& page = {}) override;
    // A device's reversal results (ok ones, of completed sweeps), newest
    // first: what its misalignment vector is made of. NotFound: no device.
    using ReversalResult = db::ReversalResult;
    std::vector<ReversalResult> device_reversals(const std::string& serial) override;
    // The station's measured pace: the median time between the points of the
    // latest completed sweep (a pause in it does not move the median), and
    // how many samples each averaged. None: no completed sweep of 2+ points.
    struct Timing {
        std::int64_t run_id = 0, sweep_id = 0;
        int points = 0, samples_per_point = 0;
        double seconds_per_point = 0;
    };
    std::optional<Timing> latest_timing();
    std::vector<LotSummary> lots(const LotFilter& filter = {}) override;
    LotStatistics lot_statistics(const std::string& lot, const std::vector<std::string>& estimators,
                                 const DateRange& range = {}, double outlier_z = kOutlierZ) override;
    // The lots of a part in time order (their first sweep), each by its judging estimator.
    std::vector<LotTrend> part_trend(const std::string& part_number, const DateRange& range = {}) override;
    // `estimator` empty: the one the lot's verdicts judged by (sine_fit if none).
    std::vector<LotDeviceRow> lot_devices(const std::string& lot, const std::string& estimator = "") override;

    // Replication: turn it on for `target` (the lab database, as the config
    // names it) or off (""). On for a target it was not on for: every row
    // committed so far is queued (parents first), in one transaction. Off:
    // the outbox is emptied. The same target again changes nothing.
    // How many entries it queued.
    std::int64_t set_replication(const std::string& target);
    std::string replication_target();  // "" when off
    std::string database_id();         // this file's name in the lab database (made by migration 7)
    // after_seq: the entries after it (the batch after one being sent: read
    // ahead while that one is in flight).
    OutboxBatch outbox_batch(std::int64_t max_entries, std::int64_t after_seq = 0);
    void outbox_sent(std::int64_t last_seq);  // deletes the entries up to it
    OutboxLag outbox_lag();

    // ---- events for the factory (schema 13, db/src/events.cpp; events.hpp) ----
    // A fault of run `run_id` (0: of no run), its {"state", "reason"}, as of
    // `occurred_utc` (a write a full disk refused comes later; "": now). Its seq.
    std::int64_t add_fault_event(std::int64_t run_id, const std::string& detail_json, const std::string& occurred_utc = "");
    std::vector<EventRow> events_after(std::int64_t seq, std::int64_t limit);  // oldest first
    std::int64_t latest_event_seq();  // 0: none
    // A publisher's place: every event up to delivered_seq is acknowledged, not
    // its kind, or a dead letter. Moved forward only (`delivered`: how many of
    // those it adds to the count).
    PublishCursor publish_cursor(const std::string& publisher);
    void set_publish_cursor(const std::string& publisher, std::int64_t seq, std::int64_t delivered);
    EventBacklog publish_backlog(const std::string& publisher);
    // Event `e` set aside, and the publisher moved past it, in one transaction.
    void park_dead_letter(const std::string& publisher, const EventRow& e, int attempts, const std::string& last_error);
    std::vector<DeadLetter> dead_letters(const std::string& publisher, bool retry_only = false);
    std::int64_t dead_letter_count(const std::string& publisher);
    std::int64_t retry_dead_letters(const std::string& publisher);  // how many are asked for again
    void dead_letter_delivered(const std::string& publisher, std::int64_t seq);
    void dead_letter_failed(const std::string& publisher, std::int64_t seq, int attempts, const std::string& last_error);
    // A lot's members as of determination `upto`: each device's latest
    // determination in the lot with an id up to it, by serial.
    std::vector<Determination> lot_members_at(const std::string& lot, std::int64_t upto);
    std::optional<SignatureRow> signature(std::int64_t id);

    // ---- people (db/src/users.cpp; users.hpp) ----
    // A new user; a name taken already is refused (StoreError, "exists").
    std::int64_t add_user(const UserRow& user);
    std::optional<UserRow> user(const std::string& name);
    std::vector<UserRow> users();  // by name
    void set_user_password(std::int64_t user_id, const std::string& password_hash);
    void set_user_pin(std::int64_t user_id, const std::string& pin_hash);  // '' : none
    // Either or both in one transaction (none given: nothing changes).
    void set_user_secrets(std::int64_t user_id, const std::optional<std::string>& password_hash,
                          const std::optional<std::string>& pin_hash);
    void set_user_disabled(std::int64_t user_id, bool disabled);  // either way clears a lockout
    // A failed sign-in: the count goes up; at `lock_after` in a row the user
    // is locked until `lock_until_utc` (and the count starts again). The count after it.
    int user_login_failed(std::int64_t user_id, int lock_after, const std::string& lock_until_utc);
    void user_logged_in(std::int64_t user_id);  // clears the count, stamps last_login_utc
    std::int64_t add_token(const TokenRow& token);
    // The user whose live token (not revoked, not expired at now_utc) has this SHA-256.
    std::optional<std::pair<UserRow, TokenRow>> token_user(const std::string& token_sha256, const std::string& now_utc);
    void revoke_token(std::int64_t token_id);
    std::vector<TokenRow> tokens_of(std::int64_t user_id);  // newest first, hashes included
    void set_user_full_name(std::int64_t user_id, const std::string& full_name);
    // Signatures (schema 10): appended, never changed. Of a record, oldest first.
    std::int64_t add_signature(const SignatureRow& signature);
    std::vector<SignatureRow> signatures(const std::string& record_kind, const std::string& record_key);
    std::vector<SignatureRow> lot_signatures(const std::string& lot) override { return signatures("lot", lot); }
    // Certificates (schema 12, db/src/certificates.cpp): the determination's,
    // issued now by `by` on `station` unless it has one already (then that
    // one). An amended one names the device's latest earlier one in the lot.
    // `issued_now`: set when this call issued it.
    CertificateRow issue_certificate(std::int64_t determination_id, const std::string& station, const std::string& by,
                                     bool* issued_now = nullptr);
    std::optional<CertificateRow> certificate(const std::string& number) override;
    std::optional<CertificateRow> determination_certificate(std::int64_t determination_id);
    std::optional<CertificateRow> certificate_by_id(std::int64_t id);

    // The tamper-evident trail (schema 11, db/src/chain.cpp): every record's
    // row a link of one hash chain, sealed before its transaction commits.
    // The first link that does not follow, row whose bytes changed, row gone
    // or row in no link (ChainReport::problem), or intact.
    ChainReport verify_chain();

    std::int64_t add_audit(const AuditEntry& entry);
    std::vector<AuditEntry> audit(const AuditFilter& filter = {}) override;

    // Runs f inside one transaction (BEGIN IMMEDIATE ... COMMIT, ROLLBACK on throw).
    template <class F>
    void transaction(const std::string& what, F&& f) {
        begin(what);
        finish(what, f);
    }
    // Runs f inside one read transaction (BEGIN ... COMMIT): every statement
    // in it sees one snapshot, and the file is locked once, not per statement.
    // Inside a transaction already, f joins it.
    template <class F>
    void read_transaction(const std::string& what, F&& f) {
        if (in_transaction()) return f();
        begin_read(what);
        finish(what, f);
    }
    // PRAGMA data_version: moves whenever another connection commits to the file.
    std::int64_t data_version();
    // "ok" when the file is sound, else SQLite's findings joined by "; ".
    // Full: PRAGMA integrity_check (tiltbenchd --check-db); else quick_check.
    std::string integrity_check(bool full = true);
    // The stored names and notes that break the text rule (db/text.hpp), one
    // line each: "devices.serial of row 7 ("MA6\u2064"): contains ...". Rows
    // from before the rule stay readable; `tiltbench db check` lists them.
    std::vector<std::string> text_rule_findings();
    // A consistent copy of the whole database at `path` while others write to
    // it (SQLite's online backup API, every page in one read transaction: the
    // copy is the database as of one commit). Written to `path`.part, checked
    // (integrity_check), flushed to disk, then renamed over `path`: a backup
    // cut off leaves no half file under the name. Throws StoreError naming the
    // file and the problem.
    struct Backup {
        std::int64_t pages = 0, bytes = 0;
        int schema_version = 0;
    };
    Backup backup_to(const std::string& path);
    void set_max_page_count(int pages);  // simulates a full disk

private:
    Store() = default;
    sqlite3_stmt* prepare(const char* sql);  // cached for the Store's life
    void exec(const char* sql, const std::string& what);
    void begin(const std::string& what);
    void begin_read(const std::string& what);
    // The rest of a transaction begun: f, then COMMIT, or ROLLBACK if f throws.
    template <class F>
    void finish(const std::string& what, F& f) {
        try {
            f();
        } catch (...) {
            rollback();
            throw;
        }
        commit(what);
    }
    bool in_transaction() const;
    void commit(const std::string& what);
    void rollback();
    [[noreturn]] void fail(const std::string& what, int rc);
    void migrate(int target);
    std::vector<EstimateRow> estimates_of(std::int64_t sweep_id, bool with_json = false);
    // The statement helpers (db/src/statement.hpp): prepare (cached), bind
    // args to ?1, ?2, ..., step; any failure names `what`.
    template <class... A>
    int execute(const char* sql, const std::string& what, const A&... args);  // rows changed
    template <class F, class... A>
    void each(const char* sql, const std::string& what, F&& row, const A&... args);  // row(const Row&) per row
    template <class F, class... A>
    bool first(const char* sql, const std::string& what, F&& row, const A&... args);  // false: no row
    void lot_members(const std::string& lot, const DateRange& range, LotMembers& out);
    std::int64_t insert_fixture_offset(const FixtureOffset& offset, const std::string& now);
    void insert_completion(const SweepCompletion& c, const std::string& now, bool mark_completed = true);
    void mark_completed(std::int64_t sweep_id, const std::string& now);
    std::int64_t insert_determination(const Determination& d);
    // The chain (chain.cpp): the pending rows sealed (inside a transaction);
    // after a write outside one, in a transaction of their own.
    void seal_chain();
    void seal_after_autocommit();
    std::string chain_genesis();
    void verify_table(const std::string& table, const std::string& all_sql, ChainReport& out);

    sqlite3* db_ = nullptr;
    std::map<const char*, sqlite3_stmt*> cache_;
    std::vector<std::int64_t> interrupted_;
    bool chained_ = false;  // schema 11 or later, and written to: the chain is sealed on every write
    bool sealing_ = false;
};

// Current UTC time, ISO 8601 with milliseconds ("2026-12-14T23:21:47.123Z").
std::string utc_now();
std::string utc_at(double unix_s);  // the same form, of a Unix time
std::optional<double> unix_of(const std::string& utc);  // that form read back (none: not that form)
// 64-bit FNV-1a of a text, as "fnv1a64:<16 hex>": what config_hash stores.
std::string text_hash(const std::string& text);

}  // namespace tiltbench::db
