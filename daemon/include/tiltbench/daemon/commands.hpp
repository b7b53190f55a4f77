// The `tiltbench` commands, callable in-process (tests) and from main().
// Each returns the process exit code: 0 done, 1 bad input, 2 usage.
#pragma once

#include <iosfwd>
#include <string>

#include "tiltbench/daemon/analysis.hpp"

namespace tiltbench::daemon {

inline constexpr int kExitOk = 0;
inline constexpr int kExitBadInput = 1;
inline constexpr int kExitUsage = 2;

struct AnalyzeArgs {
    std::string file;
    bool json = false;
    AnalyzeRequest request;  // request.source is set from file
};
int cmd_analyze(AnalyzeArgs args, std::ostream& out, std::ostream& err);

struct StackupArgs {
    std::string file;
    bool json = false;
};
int cmd_stackup(const StackupArgs& args, std::ostream& out, std::ostream& err);

// The whole file as text, or an error naming it ("cannot read X: reason").
struct FileText {
    bool ok = false;
    std::string text;
    std::string error;
};
FileText read_text_file(const std::string& path);

}  // namespace tiltbench::daemon
