// A helper program (rsvg-convert, chromium) run without a shell between:
// argv[0] looked up on PATH, stdout and stderr to /dev/null, waited for.
#pragma once

#include <string>
#include <vector>

namespace tiltbench::daemon {

// 0 when it ran and exited 0; else why not, in `error` ("not found: ...",
// "exited 1", "killed by signal 9").
int run_program(const std::vector<std::string>& argv, std::string& error);

}  // namespace tiltbench::daemon
