// tiltbench db backup / db check / db verify, and the exit codes every command returns:
// on the station's SQLite file itself, no daemon. Its own small library
// (tiltbench_db_commands), so tiltbenchd --check-db runs the same check
// without the CLI linked in.
#pragma once

#include <iosfwd>
#include <string>

namespace tiltbench::daemon {

inline constexpr int kExitOk = 0;
inline constexpr int kExitBadInput = 1;
inline constexpr int kExitUsage = 2;

// tiltbench db backup FILE / db check: on the station's SQLite file itself
// (no daemon; it may be running: the backup is SQLite's online one).
struct DbArgs {
    std::string database = "/var/lib/tiltbench/tiltbench.db";
    std::string output;  // backup: the copy
    bool force = false;  // backup: replace an existing file
};
int cmd_db_backup(const DbArgs& args, std::ostream& out, std::ostream& err);
// The full integrity check, read-only; what to do when it fails (tiltbenchd --check-db too).
int cmd_db_check(const DbArgs& args, std::ostream& out, std::ostream& err);
// The hash chain of the records (schema 11), read-only: exit 0 intact; 1 a
// break, named on `err` by table, row key and link.
int cmd_db_verify(const DbArgs& args, std::ostream& out, std::ostream& err);

}  // namespace tiltbench::daemon
