// The events for the factory (schema 13, db/migrations/013_events.sql): the
// rows the triggers write, the faults the service writes, each publisher's
// place in them and its dead letters.
#include "statement.hpp"

namespace tiltbench::db {

const char* to_string(EventKind k) {
    switch (k) {
        case EventKind::determination: return "determination";
        case EventKind::signature: return "signature";
        case EventKind::lot_release: return "lot_release";
        case EventKind::certificate: return "certificate";
        case EventKind::run_end: return "run_end";
        case EventKind::fault: return "fault";
    }
    return "determination";
}

std::optional<EventKind> event_kind(std::string_view w) {
    for (const auto k : kEventKinds)
        if (w == to_string(k)) return k;
    return std::nullopt;
}

namespace {

constexpr const char* kEventColumns =
    "SELECT e.seq, e.delivery_id, e.kind, e.subject_id, e.detail_json, e.signatures_upto, e.certificates_upto, e.occurred_utc, "
    "e.determinations_upto ";

EventRow event_from(const sql::Row& c, int at = 0) {
    EventRow e;
    e.seq = c.i64(at);
    e.delivery_id = c.text(at + 1);
    e.kind = event_kind(c.text(at + 2)).value_or(EventKind::fault);  // the schema's CHECK allows no other word
    e.subject_id = c.i64(at + 3);
    e.detail_json = c.text(at + 4);
    e.signatures_upto = c.i64(at + 5);
    e.certificates_upto = c.i64(at + 6);
    e.occurred_utc = c.text(at + 7);
    e.determinations_upto = c.i64(at + 8);
    return e;
}

}  // namespace

std::int64_t Store::add_fault_event(std::int64_t run_id, const std::string& detail_json, const std::string& occurred_utc) {
    execute("INSERT INTO events(kind, subject_id, detail_json, signatures_upto, certificates_upto, occurred_utc) VALUES "
            "('fault', ?1, ?2, (SELECT COALESCE(MAX(id), 0) FROM signatures), (SELECT COALESCE(MAX(id), 0) FROM certificates), "
            "COALESCE(NULLIF(?3, ''), strftime('%Y-%m-%dT%H:%M:%fZ', 'now')))",
            "record the fault of run " + std::to_string(run_id), run_id, detail_json, occurred_utc);
    return sqlite3_last_insert_rowid(db_);
}

std::vector<EventRow> Store::events_after(std::int64_t seq, std::int64_t limit) {
    static const std::string q = std::string(kEventColumns) + "FROM events e WHERE e.seq > ?1 ORDER BY e.seq LIMIT ?2";
    std::vector<EventRow> out;
    each(q.c_str(), "read the events after " + std::to_string(seq), [&](const sql::Row& c) { out.push_back(event_from(c)); },
         seq, limit);
    return out;
}

std::int64_t Store::latest_event_seq() {
    std::int64_t seq = 0;
    first("SELECT COALESCE(MAX(seq), 0) FROM events", "read the latest event", [&](const sql::Row& c) { seq = c.i64(0); });
    return seq;
}

PublishCursor Store::publish_cursor(const std::string& publisher) {
    PublishCursor out;
    first("SELECT delivered_seq, delivered, updated_utc FROM publish_cursors WHERE publisher = ?1",
          "read the place of publisher " + publisher, [&](const sql::Row& c) {
              out.delivered_seq = c.i64(0);
              out.delivered = c.i64(1);
              out.updated_utc = c.text(2);
          },
          publisher);
    return out;
}

void Store::set_publish_cursor(const std::string& publisher, std::int64_t seq, std::int64_t delivered) {
    const std::string what = "move publisher " + publisher + " past event " + std::to_string(seq);
    execute("INSERT INTO publish_cursors(publisher, delivered_seq, delivered, updated_utc) VALUES (?1, ?2, ?3, ?4) "
            "ON CONFLICT(publisher) DO UPDATE SET delivered_seq = MAX(delivered_seq, excluded.delivered_seq), "
            "delivered = delivered + excluded.delivered, updated_utc = excluded.updated_utc",
            what, publisher, seq, delivered, utc_now());
}

EventBacklog Store::publish_backlog(const std::string& publisher) {
    EventBacklog b;
    first("SELECT COUNT(*), MIN(e.occurred_utc) FROM events e "
          "WHERE e.seq > COALESCE((SELECT delivered_seq FROM publish_cursors WHERE publisher = ?1), 0)",
          "read the backlog of publisher " + publisher, [&](const sql::Row& c) {
              b.events = c.i64(0);
              if (!c.null(1)) b.oldest_utc = c.text(1);
          },
          publisher);
    return b;
}

void Store::park_dead_letter(const std::string& publisher, const EventRow& e, int attempts, const std::string& last_error) {
    transaction("set event " + std::to_string(e.seq) + " aside as a dead letter of " + publisher, [&] {
        execute("INSERT INTO dead_letters(publisher, seq, attempts, last_error, parked_utc) VALUES (?1, ?2, ?3, ?4, ?5) "
                "ON CONFLICT(publisher, seq) DO UPDATE SET attempts = attempts + excluded.attempts, "
                "last_error = excluded.last_error, parked_utc = excluded.parked_utc, retry = 0",
                "park a dead letter", publisher, e.seq, attempts, last_error, utc_now());
        set_publish_cursor(publisher, e.seq, 0);
    });
}

std::vector<DeadLetter> Store::dead_letters(const std::string& publisher, bool retry_only) {
    static const std::string q = std::string(kEventColumns) +
                                 ", d.attempts, d.last_error, d.parked_utc, d.retry FROM dead_letters d JOIN events e ON e.seq = d.seq "
                                 "WHERE d.publisher = ?1 AND (d.retry = 1 OR ?2 = 0) ORDER BY d.seq";
    std::vector<DeadLetter> out;
    each(q.c_str(), "read the dead letters of publisher " + publisher,
         [&](const sql::Row& c) {
             DeadLetter d;
             d.publisher = publisher;
             d.event = event_from(c);
             d.attempts = c.i32(9);
             d.last_error = c.text(10);
             d.parked_utc = c.text(11);
             d.retry = c.flag(12);
             out.push_back(std::move(d));
         },
         publisher, retry_only);
    return out;
}

std::int64_t Store::dead_letter_count(const std::string& publisher) {
    std::int64_t n = 0;
    first("SELECT COUNT(*) FROM dead_letters WHERE publisher = ?1", "count the dead letters of " + publisher,
          [&](const sql::Row& c) { n = c.i64(0); }, publisher);
    return n;
}

std::int64_t Store::retry_dead_letters(const std::string& publisher) {
    return execute("UPDATE dead_letters SET retry = 1 WHERE publisher = ?1", "ask for the dead letters of " + publisher + " again",
                   publisher);
}

void Store::dead_letter_delivered(const std::string& publisher, std::int64_t seq) {
    transaction("deliver dead letter " + std::to_string(seq) + " of " + publisher, [&] {
        execute("DELETE FROM dead_letters WHERE publisher = ?1 AND seq = ?2", "drop the delivered dead letter", publisher, seq);
        execute("UPDATE publish_cursors SET delivered = delivered + 1, updated_utc = ?2 WHERE publisher = ?1",
                "count the delivered dead letter", publisher, utc_now());
    });
}

void Store::dead_letter_failed(const std::string& publisher, std::int64_t seq, int attempts, const std::string& last_error) {
    execute("UPDATE dead_letters SET attempts = attempts + ?3, last_error = ?4, retry = 0 WHERE publisher = ?1 AND seq = ?2",
            "note the failed retry of dead letter " + std::to_string(seq), publisher, seq, attempts, last_error);
}

std::optional<SignatureRow> Store::signature(std::int64_t id) {
    std::optional<SignatureRow> out;
    first("SELECT id, record_kind, record_key, user_name, printed_name, role, meaning, comment, signed_utc, record_sha256 "
          "FROM signatures WHERE id = ?1",
          "read signature " + std::to_string(id),
          [&](const sql::Row& c) {
              out = SignatureRow{c.i64(0), c.text(1), c.text(2), c.text(3), c.text(4), c.text(5),
                                 signature_meaning(c.text(6)).value_or(SignatureMeaning::reviewed), c.text(7), c.text(8), c.text(9), ""};
          },
          id);
    return out;
}

}  // namespace tiltbench::db
