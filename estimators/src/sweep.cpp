#include "tiltbench/estimators/sweep.hpp"

#include "tiltbench/core/format.hpp"
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

namespace tiltbench::est {
namespace {

InputError point_error(std::size_t i, const std::string& what) {
    return {"point " + std::to_string(i + 1) + ": " + what, i};
}

// ln Γ(a), a > 0: shift up to a ≥ 10, then Stirling's series
// ln Γ(a) = (a − ½) ln a − a + ½ ln 2π + 1/(12a) − 1/(360a³) + 1/(1260a⁵).
double log_gamma(double a) {
    double shift = 0.0;
    while (a < 10.0) shift -= std::log(a++);
    const double r = 1.0 / a, r2 = r * r;
    return shift + (a - 0.5) * std::log(a) - a + 0.91893853320467274 + r * (1.0 / 12 - r2 * (1.0 / 360 - r2 / 1260));
}

// Regularised upper incomplete gamma Q(a, x) = Γ(a, x)/Γ(a): the series for
// P when x < a + 1, else the continued fraction for Q (modified Lentz).
double gamma_q(double a, double x) {
    if (x <= 0.0) return 1.0;
    const double front = std::exp(-x + a * std::log(x) - log_gamma(a));
    if (x < a + 1.0) {
        double term = 1.0 / a, sum = term;
        for (int k = 1; k < 1000 && std::fabs(term) > 1e-15 * sum; ++k) sum += term *= x / (a + k);
        return std::max(0.0, 1.0 - front * sum);
    }
    constexpr double tiny = 1e-300;
    double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
    for (int k = 1; k < 1000; ++k) {
        const double an = -k * (k - a);
        b += 2.0;
        d = an * d + b;
        d = std::fabs(d) < tiny ? tiny : d;
        c = b + an / c;
        c = std::fabs(c) < tiny ? tiny : c;
        d = 1.0 / d;
        const double del = d * c;
        h *= del;
        if (std::fabs(del - 1.0) < 1e-15) break;
    }
    return front * h;
}

}  // namespace

// Bartlett's test of one variance: with ν_i = n_i − 1, N = Σ ν_i and the pooled
// s_p² = Σ ν_i s_i² / N,
//   T = [N ln s_p² − Σ ν_i ln s_i²] / C,  C = 1 + (Σ 1/ν_i − 1/N) / (3(k − 1)),
// which is χ²(k − 1) when every point has the same σ.
double bartlett_p(const std::vector<double>& std_v, const std::vector<double>& count) {
    const std::size_t k = std_v.size();
    if (k < 2 || count.size() != k) return 1.0;
    double big_n = 0, pooled = 0, sum_log = 0, sum_inv = 0;
    for (std::size_t i = 0; i < k; ++i) {
        const double nu = count[i] - 1.0;
        if (!(nu > 0.0) || !(std_v[i] > 0.0)) return 1.0;
        big_n += nu;
        pooled += nu * std_v[i] * std_v[i];
        sum_log += nu * 2.0 * std::log(std_v[i]);
        sum_inv += 1.0 / nu;
    }
    pooled /= big_n;
    const double df = static_cast<double>(k - 1);
    const double c = 1.0 + (sum_inv - 1.0 / big_n) / (3.0 * df);
    const double t = (big_n * std::log(pooled) - sum_log) / c;
    return gamma_q(df / 2.0, std::max(0.0, t) / 2.0);
}

double chi2_upper_p(double chi2, double dof) {
    if (!(dof > 0.0)) return 1.0;
    return gamma_q(dof / 2.0, std::max(0.0, chi2) / 2.0);
}

namespace {

// The first point of `c` whose values are unusable, or none.
std::optional<InputError> bad_point(const Channel& c, bool has_std, bool own_angle_std, bool has_count) {
    const std::size_t n = c.angle_deg.size();
    for (std::size_t i = 0; i < n; ++i) {
        if (!std::isfinite(c.angle_deg[i])) return point_error(i, "angle is not a finite number");
        if (std::fabs(c.angle_deg[i]) > kMaxAbsAngleDeg)
            return point_error(i, strformat("angle %g deg is outside -%g..+%g deg (not an inclinometer reading)",
                                                 c.angle_deg[i], kMaxAbsAngleDeg, kMaxAbsAngleDeg));
        if (!std::isfinite(c.output_v[i])) return point_error(i, "output is not a finite number");
        if (std::fabs(c.output_v[i]) > kMaxAbsOutputV)
            return point_error(i, strformat("output %g V is outside -%g..+%g V (a wrong unit, or a glitch)",
                                                 c.output_v[i], kMaxAbsOutputV, kMaxAbsOutputV));
        if (has_std && !(std::isfinite(c.output_std_v[i]) && c.output_std_v[i] > 0.0))
            return point_error(i, strformat("output standard deviation %g V is not a positive number",
                                           c.output_std_v[i]));
        if (has_std && c.output_std_v[i] > kMaxAbsOutputV)
            return point_error(i, strformat("output standard deviation %g V is above %g V", c.output_std_v[i],
                                                 kMaxAbsOutputV));
        if (own_angle_std && !(std::isfinite(c.angle_std_deg[i]) && c.angle_std_deg[i] >= 0.0 &&
                               c.angle_std_deg[i] <= kMaxAbsAngleDeg))
            return point_error(i, strformat("angle standard deviation %g deg is not a number from 0 to %g",
                                                 c.angle_std_deg[i], kMaxAbsAngleDeg));
        if (has_count && !(std::isfinite(c.sample_count[i]) && c.sample_count[i] >= 1.0 && c.sample_count[i] <= kMaxSampleCount &&
                           c.sample_count[i] == std::floor(c.sample_count[i])))
            return point_error(i, strformat("sample count %g is not a whole number from 1 to 1e9", c.sample_count[i]));
    }
    return std::nullopt;
}

}  // namespace

std::size_t most_points_within(const Sweep& s, double span_deg) {
    std::size_t most = 0, lo = 0;
    for (std::size_t hi = 0; hi < s.size(); ++hi) {
        while (s.angle_deg[hi] - s.angle_deg[lo] > span_deg) ++lo;
        most = std::max(most, hi - lo + 1);
    }
    return most;
}

Sweep binned(const Sweep& s, std::size_t per_bin) {
    Sweep out;
    out.nominal_phase_deg = s.nominal_phase_deg;
    out.sigma_v_rel_sd = s.sigma_v_rel_sd;
    out.input_points = s.input_points;
    out.notes = s.notes;
    const bool weighted = s.weighted(), angle_sd = !s.sigma_angle_deg.empty();
    per_bin = std::max<std::size_t>(per_bin, 1);
    for (std::size_t i = 0; i < s.size(); i += per_bin) {
        const std::size_t end = std::min(i + per_bin, s.size());
        double sw = 0.0, sa = 0.0, sv = 0.0, sa2 = 0.0;
        for (std::size_t j = i; j < end; ++j) {
            const double w = weighted ? 1.0 / (s.sigma_v[j] * s.sigma_v[j]) : 1.0;
            sw += w;
            sa += w * s.angle_deg[j];
            sv += w * s.output_v[j];
            if (angle_sd) sa2 += s.sigma_angle_deg[j] * s.sigma_angle_deg[j];
        }
        const double m = static_cast<double>(end - i);
        out.angle_deg.push_back(sa / sw);
        out.output_v.push_back(sv / sw);
        if (weighted) out.sigma_v.push_back(1.0 / std::sqrt(sw));
        if (angle_sd) out.sigma_angle_deg.push_back(std::sqrt(sa2 / m) / std::sqrt(m));
    }
    return out;
}

double wrap180_deg(double angle_deg) {
    if (angle_deg > -180.0 && angle_deg <= 180.0) return angle_deg;
    double a = std::fmod(angle_deg, 360.0);
    if (a <= -180.0) a += 360.0;
    if (a > 180.0) a -= 360.0;
    return a;
}

namespace {

// Why the channel's columns cannot be one sweep (lengths, the stated noise,
// the phase, a bad point), if they cannot.
std::optional<InputError> channel_error(const Channel& c) {
    const std::size_t n = c.angle_deg.size();
    const auto count_error = [&](const char* what, std::size_t have) -> std::optional<InputError> {
        return InputError{std::string(what) + " have " + std::to_string(have) + " values for " + std::to_string(n) + " points",
                          std::nullopt};
    };
    if (c.output_v.size() != n)
        return InputError{"angle and output have different lengths (" + std::to_string(n) + " and " +
                              std::to_string(c.output_v.size()) + ")",
                          std::nullopt};
    if (!c.output_std_v.empty() && c.output_std_v.size() != n) return count_error("output deviations", c.output_std_v.size());
    // The angles' deviations: measured per point, else the instrument's stated noise for every point.
    if (!(std::isfinite(c.stated_angle_noise_deg) && c.stated_angle_noise_deg >= 0.0 &&
          c.stated_angle_noise_deg <= kMaxAbsAngleDeg))
        return InputError{strformat("the stated angle noise %g deg is not a number from 0 to %g", c.stated_angle_noise_deg,
                                    kMaxAbsAngleDeg),
                          std::nullopt};
    if (!c.angle_std_deg.empty() && c.angle_std_deg.size() != n) return count_error("angle deviations", c.angle_std_deg.size());
    if (!c.sample_count.empty() && c.sample_count.size() != n) return count_error("sample counts", c.sample_count.size());
    if (!std::isfinite(c.nominal_phase_deg)) return InputError{"nominal phase is not a finite number", std::nullopt};
    return bad_point(c, !c.output_std_v.empty(), !c.angle_std_deg.empty(), !c.sample_count.empty());
}

// Whether the points' output deviations weight the fit (1/sigma^2), and the
// note that says why or why not: not from too few samples a point, nor when
// they agree with one noise level (Bartlett's test).
bool weights_used(const Channel& c, std::string& note) {
    const bool has_std = !c.output_std_v.empty(), has_count = !c.sample_count.empty();
    if (!has_std || !has_count) return has_std;
    const double fewest = *std::min_element(c.sample_count.begin(), c.sample_count.end());
    if (fewest < kMinSamplesForWeights) {
        note = strformat("per-point deviations not used as weights: a point averages only %g samples "
                         "(%g needed for a deviation to be trusted); unweighted fit",
                         fewest, kMinSamplesForWeights);
        return false;
    }
    if (const double p = bartlett_p(c.output_std_v, c.sample_count); p >= kHomogeneityLevel) {
        note = strformat("per-point deviations agree with one noise level (Bartlett p = %.2g): "
                         "unweighted fit (weights estimated from %g samples would only add scatter)",
                         p, fewest);
        return false;
    } else {
        note = strformat("per-point deviations differ (Bartlett p = %.2g): weighted by 1/sigma^2", p);
        return true;
    }
}

// The channel's points sorted by angle, each run of exact duplicates
// averaged: the mean's variance is the sum of the variances over m^2. A
// point's angle deviation is its own when it has one (given and above 0),
// else the stated noise; `stated_points` counts the latter.
Sweep merged(const Channel& c, bool use_std, std::size_t& stated_points, std::size_t& duplicates, bool& sorted) {
    const std::size_t n = c.angle_deg.size();
    const bool has_count = !c.sample_count.empty(), own_angle_std = !c.angle_std_deg.empty();
    const bool has_angle_std = own_angle_std || c.stated_angle_noise_deg > 0.0;
    const auto angle_std = [&](std::size_t i) {
        return own_angle_std && c.angle_std_deg[i] > 0.0 ? c.angle_std_deg[i] : c.stated_angle_noise_deg;
    };
    std::vector<std::size_t> order(n);
    std::iota(order.begin(), order.end(), std::size_t{0});
    sorted = std::is_sorted(c.angle_deg.begin(), c.angle_deg.end());
    if (!sorted)
        std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return c.angle_deg[a] < c.angle_deg[b]; });
    Sweep s;
    s.nominal_phase_deg = c.nominal_phase_deg;
    s.input_points = n;
    s.angle_deg.reserve(n);
    s.output_v.reserve(n);
    if (use_std) s.sigma_v.reserve(n);
    if (has_angle_std) s.sigma_angle_deg.reserve(n);
    for (std::size_t k = 0; k < n;) {
        std::size_t end = k + 1;  // the run of duplicates [k, end)
        while (end < n && c.angle_deg[order[end]] == c.angle_deg[order[k]]) ++end;
        const double m = static_cast<double>(end - k);
        double sum_v = 0.0, sum_var = 0.0, sum_angle_var = 0.0;
        for (std::size_t j = k; j < end; ++j) {
            const std::size_t i = order[j];
            const double count = has_count ? c.sample_count[i] : 1.0;
            sum_v += c.output_v[i];
            if (has_angle_std) {
                sum_angle_var += angle_std(i) * angle_std(i) / count;
                stated_points += !(own_angle_std && c.angle_std_deg[i] > 0.0);
            }
            if (use_std) sum_var += c.output_std_v[i] * c.output_std_v[i] / count;
        }
        s.angle_deg.push_back(c.angle_deg[order[k]]);
        s.output_v.push_back(sum_v / m);
        if (use_std) s.sigma_v.push_back(std::sqrt(sum_var) / m);
        if (has_angle_std) s.sigma_angle_deg.push_back(std::sqrt(sum_angle_var) / m);
        duplicates += end - k - 1;
        k = end;
    }
    return s;
}

}  // namespace

PreparedSweep prepare_sweep(const Channel& c) {
    PreparedSweep out;
    if (auto bad = channel_error(c)) {
        out.error = std::move(*bad);
        return out;
    }
    std::string weight_note;
    const bool use_std = weights_used(c, weight_note);
    std::size_t stated_points = 0, duplicates = 0;
    bool sorted = true;
    Sweep s = merged(c, use_std, stated_points, duplicates, sorted);
    if (!sorted) s.notes.push_back("input was not sorted by angle: sorted");
    if (stated_points > 0 && c.stated_angle_noise_deg > 0.0)
        s.notes.push_back(strformat("angle deviations: the inclinometer's stated noise, %.3g deg a reading, for %zu "
                                    "of %zu points (the data have none of their own there)",
                                    c.stated_angle_noise_deg, stated_points, c.angle_deg.size()));
    if (!weight_note.empty()) s.notes.push_back(weight_note);
    if (duplicates > 0) s.notes.push_back(std::to_string(duplicates) + " point(s) at duplicate angles averaged");

    if (s.size() < kMinPoints) {
        out.error = InputError{std::to_string(s.size()) + " distinct angle(s), at least " + std::to_string(kMinPoints) + " are needed",
                               std::nullopt};
        return out;
    }
    const auto [lo, hi] = std::minmax_element(s.output_v.begin(), s.output_v.end());
    const double scale = std::max({1.0, std::fabs(*lo), std::fabs(*hi)});
    constexpr double kFlatRelative = 1e-12;
    if (*hi - *lo <= kFlatRelative * scale) {
        out.error = InputError{strformat("the signal is flat (every output is %.6g V): no sensitivity to fit", *lo), std::nullopt};
        return out;
    }
    out.sweep = std::move(s);
    return out;
}

}  // namespace tiltbench::est
