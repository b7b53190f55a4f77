// Fuzz target: any bytes as a station config, through the loader (every
// error at once with its JSON path) and the effective config it makes.
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/analysis.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    const auto loaded = tiltbench::config::load_station(text, "fuzz.json");
    if (loaded.station) {
        (void)tiltbench::daemon::json_text(loaded.station->effective);
        for (const auto& p : loaded.station->profiles) (void)loaded.station->profile(p.name);
    } else if (loaded.errors.empty()) {
        __builtin_trap();  // refused without saying why
    }
    return 0;
}
