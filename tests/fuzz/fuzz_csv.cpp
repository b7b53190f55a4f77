// Fuzz target: any bytes as a sweep CSV file, through the reader, every
// estimator and both report formats. Bad input must be an error with a
// line number, never a crash, a hang or unbounded memory.
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

#include "tiltbench/daemon/analysis.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    tiltbench::daemon::AnalyzeRequest rq;
    rq.source = "fuzz.csv";
    rq.columns = {tiltbench::daemon::kAllColumns};
    rq.suite.bootstrap.replicates = 10;  // the code paths, not the statistics
    const auto outcome = tiltbench::daemon::analyze_csv(text, rq);
    if (outcome.report) {
        (void)tiltbench::daemon::json_text(tiltbench::daemon::report_json(*outcome.report));
        (void)tiltbench::daemon::report_text(*outcome.report);
    } else if (outcome.error.empty()) {
        __builtin_trap();  // refused without saying why
    }
    return 0;
}
