// A whole file as text ("-": standard input), or an error naming it and
// the reason ("cannot read X: it is a directory"); at most 256 MiB.
#pragma once

#include <string>

namespace tiltbench::core {

struct FileText {
    bool ok = false;
    std::string text;
    std::string error;
};
FileText read_text_file(const std::string& path);

}  // namespace tiltbench::core
