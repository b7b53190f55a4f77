// `tiltbench analyze` on dense sweeps (issue 29): 10², 10⁴, 10⁵ and 10⁶ rows
// of the paper's arc at 2 mV, the real binary as a user runs it (every
// estimator, the 200-replicate bootstrap), against a bare fit of the same
// file in the same run: read it with strtod and solve the 3×3 normal
// equations of V = A + P sin θ + Q cos θ once, the least any analysis costs.
// Each size `rounds` times, alternating; medians of wall time and of the
// child's peak RSS (wait4), time per row, and the ratio to the bare fit;
// 10⁶ rows also as the station's five-column points.csv ("5 c").
// Linear analysis shows as a flat time per row; the target is 10⁶ rows in
// under 10 s and 300 MB.
//
//   build/bench/bench_analyze [rounds=3]
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace fs = std::filesystem;

namespace {

struct Sample {
    double seconds = 0, rss_mb = 0;
    int code = -1;
};

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
}

// `full`: the five columns of the station's points.csv (deviations and counts too).
fs::path write_sweep(const fs::path& dir, long rows, bool full) {
    const auto p = dir / ("sweep-" + std::to_string(rows) + (full ? "-full" : "") + ".csv");
    std::ofstream out(p);
    out << (full ? "angle_deg,angle_deg_std,output_v,output_v_std,output_v_n\n" : "angle_deg,output_v\n");
    std::mt19937_64 rng(static_cast<std::uint64_t>(rows));
    std::normal_distribution<double> noise(0.0, 0.002);
    char line[64];
    for (long i = 0; i < rows; ++i) {
        const double a = -110.0 + 200.0 * static_cast<double>(i) / static_cast<double>(rows - 1);
        const double v = 2.09 + 0.1 * std::sin((a + 0.42) * M_PI / 180) + noise(rng);
        if (full) std::snprintf(line, sizeof line, "%.6f,0.01,%.7f,0.002,16\n", a, v);
        else std::snprintf(line, sizeof line, "%.6f,%.7f\n", a, v);
        out << line;
    }
    return p;
}

// The real binary in a child; its wall time and peak RSS.
Sample run_analyze(const fs::path& file) {
    const auto t0 = std::chrono::steady_clock::now();
    const pid_t pid = fork();
    if (pid == 0) {
        const int null_fd = open("/dev/null", O_WRONLY);
        if (null_fd >= 0) dup2(null_fd, STDOUT_FILENO);
        execl(TILTBENCH_CLI, "tiltbench", "analyze", file.c_str(), static_cast<char*>(nullptr));
        _exit(127);
    }
    int status = 0;
    rusage ru{};
    wait4(pid, &status, 0, &ru);
    Sample s;
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    s.rss_mb = static_cast<double>(ru.ru_maxrss) / 1024.0;
    s.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return s;
}

// The peer: read the file and fit the sine once (no estimator, no bootstrap).
Sample bare_fit(const fs::path& file, bool full) {
    const auto t0 = std::chrono::steady_clock::now();
    std::FILE* f = std::fopen(file.c_str(), "r");
    char line[256];
    double n[3][3] = {}, r[3] = {};
    if (f && std::fgets(line, sizeof line, f)) {
        while (std::fgets(line, sizeof line, f)) {
            char* end = nullptr;
            const double a = std::strtod(line, &end) * M_PI / 180;
            if (full) std::strtod(end + 1, &end);  // angle_deg_std
            const double v = std::strtod(end + 1, nullptr);
            const double x[3] = {1.0, std::sin(a), std::cos(a)};
            for (int i = 0; i < 3; ++i) {
                r[i] += x[i] * v;
                for (int j = 0; j < 3; ++j) n[i][j] += x[i] * x[j];
            }
        }
    }
    if (f) std::fclose(f);
    // Cramer's rule on the 3×3 normal equations for P and Q; E = atan2(Q, P).
    auto det = [](double m[3][3]) {
        return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
               m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    };
    double coef[3];
    for (int k = 0; k < 3; ++k) {
        double m[3][3];
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) m[i][j] = j == k ? r[i] : n[i][j];
        coef[k] = det(m) / det(n);
    }
    Sample s;
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    s.code = std::isfinite(std::atan2(coef[2], coef[1])) ? 0 : 1;
    return s;
}

}  // namespace

int main(int argc, char** argv) {
    const int rounds = argc > 1 ? std::max(1, std::atoi(argv[1])) : 3;
    char tmpl[] = "/tmp/bench-analyze-XXXXXX";
    if (!mkdtemp(tmpl)) return 1;
    const fs::path dir = tmpl;
    std::printf("%16s %10s %10s %12s %10s %12s %8s\n", "rows", "analyze s", "peak MB", "us a row", "bare s",
                "analyze/bare", "exit");
    int failed = 0;
    const std::pair<long, bool> sizes[] = {{100L, false}, {10'000L, false}, {100'000L, false}, {1'000'000L, false}, {1'000'000L, true}};
    for (const auto& [rows, full] : sizes) {
        const auto file = write_sweep(dir, rows, full);
        std::vector<double> t, rss, bare;
        int code = 0;
        for (int k = 0; k < rounds; ++k) {
            const auto a = run_analyze(file);
            const auto b = bare_fit(file, full);
            t.push_back(a.seconds);
            rss.push_back(a.rss_mb);
            bare.push_back(b.seconds);
            code = std::max(code, a.code);
        }
        const double mt = median(t), mb = median(bare);
        std::printf("%10ld %5s %10.3f %10.1f %12.2f %10.4f %12.1f %8d\n", rows, full ? "(5 c)" : "", mt, median(rss), 1e6 * mt / rows, mb, mt / mb,
                    code);
        if (code != 0) ++failed;
        if (rows == 1'000'000L && (mt > 10.0 || median(rss) > 300.0)) {
            std::printf("  10^6 rows%s: over the target (10 s, 300 MB)\n", full ? ", five columns" : "");
            ++failed;
        }
    }
    fs::remove_all(dir);
    return failed == 0 ? 0 : 1;
}
