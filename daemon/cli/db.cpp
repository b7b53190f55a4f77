// tiltbench db backup / db check: the station's SQLite file, directly.
#include <filesystem>
#include <ostream>

#include "tiltbench/daemon/db_commands.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

namespace {

db::Store open_read_only(const std::string& path) {
    db::OpenOptions o;
    o.read_only = true;
    o.check = false;  // the full check is the caller's
    return db::Store::open(path, o);
}

}  // namespace

int cmd_db_backup(const DbArgs& a, std::ostream& out, std::ostream& err) {
    namespace fs = std::filesystem;
    if (!fs::exists(a.database)) {
        err << "tiltbench db backup: database " << a.database << " does not exist (--database names another)\n";
        return kExitBadInput;
    }
    if (fs::exists(a.output) && !a.force) {
        err << "tiltbench db backup: " << a.output << " exists; give another name or --force to replace it\n";
        return kExitBadInput;
    }
    std::error_code ec;
    if (fs::equivalent(a.database, a.output, ec)) {
        err << "tiltbench db backup: " << a.output << " is the database itself\n";
        return kExitBadInput;
    }
    try {
        auto store = open_read_only(a.database);
        const auto b = store.backup_to(a.output);
        out << "backed up " << a.database << " to " << a.output << ": " << b.pages << " pages, " << b.bytes << " bytes, schema "
            << b.schema_version << ", integrity ok\n";
        return kExitOk;
    } catch (const db::StoreError& e) {
        err << "tiltbench db backup: " << e.what() << "\n";
        return kExitBadInput;
    }
}

int cmd_db_check(const DbArgs& a, std::ostream& out, std::ostream& err) {
    if (!std::filesystem::exists(a.database)) {
        err << "database " << a.database << " does not exist\n";
        return kExitBadInput;
    }
    try {
        auto store = open_read_only(a.database);
        const auto found = store.integrity_check(true);
        if (found == "ok") {
            out << a.database << ": ok (schema " << store.schema_version() << ", full integrity check)\n";
            // Names stored before the text rule: readable, listed to fix by hand (not damage: the exit stays 0).
            const auto names = store.text_rule_findings();
            if (!names.empty())
                out << names.size() << " stored name(s) break the text rule (docs: README, \"Names\"); readable as they are:\n";
            for (const auto& n : names) out << "  " << n << "\n";
            return kExitOk;
        }
        err << a.database << " is damaged: " << found << "\n";
    } catch (const db::StoreError& e) {
        err << a.database << " cannot be checked: " << e.what() << "\n";
    }
    err << "keep a copy of the file, then restore the last backup (README: Backups), or recover what it holds with: sqlite3 "
        << a.database << " .recover | sqlite3 " << a.database << ".recovered\n";
    return kExitBadInput;
}

int cmd_db_verify(const DbArgs& a, std::ostream& out, std::ostream& err) {
    if (!std::filesystem::exists(a.database)) {
        err << "database " << a.database << " does not exist\n";
        return kExitBadInput;
    }
    try {
        auto store = open_read_only(a.database);
        if (store.schema_version() < 11) {
            err << a.database << " has schema " << store.schema_version()
                << ", from before the hash chain (11): tiltbenchd chains its records when it opens it\n";
            return kExitBadInput;
        }
        const auto r = store.verify_chain();
        if (r.intact()) {
            out << a.database << ": intact, " << r.links << " links, " << r.rows << " rows as chained";
            if (r.pending) out << " (" << r.pending << " written and not chained yet: tiltbenchd chains them at its next write)";
            out << "\n";
            return kExitOk;
        }
        err << a.database << ": the chain is broken at table " << r.table << ", row " << r.key << ": " << r.problem << "\n";
    } catch (const db::StoreError& e) {
        err << a.database << " cannot be verified: " << e.what() << "\n";
    }
    return kExitBadInput;
}

}  // namespace tiltbench::daemon
