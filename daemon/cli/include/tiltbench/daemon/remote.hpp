// The `tiltbench` commands that talk to tiltbenchd: station, sweep
// start|list|status|show|pause|resume|abort|points, campaign
// start|list|show|follow|resume|abort, device list|history, lot
// list|show|export, part trend, audit, user list|add|passwd|disable|enable|token|whoami.
// Exit codes scripts can trust: 0 done, 1 refused (the daemon's reason is
// printed), 2 usage, 3 daemon unreachable, 4 token refused, 5 busy (another
// sweep runs / not in that state), 6 version mismatch, 7 the followed run
// ended other than completed, 8 detached from a followed run that goes on.
#pragma once

#include <iosfwd>
#include <string>

#include "tiltbench/daemon/commands.hpp"
#include <vector>

namespace tiltbench::daemon {

inline constexpr int kRemoteOk = 0, kRemoteRefused = 1, kRemoteUsage = 2, kRemoteUnreachable = 3, kRemoteAuth = 4,
                     kRemoteBusy = 5, kRemoteVersion = 6, kRemoteRunEnded = 7, kRemoteDetached = 8;

struct RemoteArgs {
    std::string command;  // "station", "sweep start", "sweep status", ..., "lot show"
    std::string url;  // empty: the station config's (tiltbench main fills it)
    std::string token_file;
    bool json = false;
    // sweep start
    std::vector<std::string> devices;
    std::string lot, part_number, profile, operator_name;
    std::string customer, received_date, item_condition;  // whom for, the items' receipt (their certificates say it)
    int orientation = 0;
    long long partner = 0;
    std::vector<int> orientations;  // campaign start
    bool follow = false;
    bool tty = false;          // stdout is a terminal: progress bar instead of lines
    bool interactive = false;  // stdin is a terminal: keys answer prompts
    bool no_verdict = false;           // "verdict": false
    std::string calibration_override;  // the reason an overdue calibration is accepted
    // others (sweep show/follow/…, prompt done/abort)
    long long id = 0;
    std::string serial;
    // lists: sweep list, device list, lot list, audit (empty / 0: no filter)
    std::string device, station, state, since, until, prefix, after, estimator;
    long long limit = 0, before = 0, offset = 0, run = 0;
    bool csv = false;  // device history, lot export: CSV instead of the table
    // sweep points, lot export: the description as `#` lines before the header
    // (else it is the route's NAME.csv-metadata.json), a UTF-8 BOM first (Excel)
    bool with_metadata = false, bom = false;
    // determination review: "accept" or "reject", and the engineer's note
    std::string decision, note;
    // user list|add|passwd|disable|enable|token|whoami: the user's name, role,
    // the token's label; the password from stdin's first line (else asked on the
    // terminal), and the PIN (--pin) from the next line
    std::string user_name, role, label, full_name;
    std::string meaning;  // determination sign, lot sign: reviewed, approved, rejected (the comment: note)
    bool password_stdin = false, with_pin = false;
    // certificate
    std::string output;
    bool pdf = false;
    // config set part|profile|instrument|laboratory [KEY] --file FILE ("-": stdin)
    std::string config_kind, config_key, config_file;
    std::string publisher;  // publish dead-letters|retry NAME
};

int cmd_remote(const RemoteArgs& args, std::ostream& out, std::ostream& err);

// tiltbench plan --station: the station's measured time a point (GET
// /api/v1/station's "timing", less its sampling at plan.sample_s a sample)
// as plan.point_s, then the plan.
int cmd_plan_from_station(PlanArgs plan, const RemoteArgs& args, std::ostream& out, std::ostream& err);

}  // namespace tiltbench::daemon
