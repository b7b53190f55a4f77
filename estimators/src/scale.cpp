#include "tiltbench/estimators/scale.hpp"

#include <Eigen/Dense>
#include <cmath>

#include "linear_model.hpp"
#include "tiltbench/core/format.hpp"

namespace tiltbench::est {
namespace {

constexpr int kMaxIterations = 50;
constexpr double kStepTolerance = 1e-10;
// A chirp and the 2nd harmonic separate on a full circle; on the paper's
// −110…+90° they do not (Gauss–Newton wanders off: κ is not determined).
constexpr double kMinArcDeg = 300.0;
constexpr double kMaxAbsKappa = 0.2;  // beyond, it is not an inclinometer's scale

}  // namespace

ScaleFit inclinometer_scale(const Sweep& s) {
    ScaleFit out;
    if (s.arc_deg() < kMinArcDeg) {
        out.error = strformat("the sweep spans %.1f deg; the scale check needs at least %.0f", s.arc_deg(), kMinArcDeg);
        return out;
    }
    const detail::Trig t(s);
    const auto lin = detail::fit_harmonics<5>(s, t, s.output_v.data());
    if (!lin.ok) {
        out.error = "the sweep's angles do not determine a sine";
        return out;
    }
    const std::size_t n = s.size();
    auto weight = [&](std::size_t i) { return s.weighted() ? 1.0 / (s.sigma_v[i] * s.sigma_v[i]) : 1.0; };
    using Vec = Eigen::Matrix<double, 6, 1>;
    using Mat = Eigen::Matrix<double, 6, 6>;
    Vec p;  // A, P, Q, P2, Q2, κ
    p << lin.coef(0), lin.coef(1), lin.coef(2), lin.coef(3), lin.coef(4), 0.0;
    Mat jtj;
    double rss = 0.0;
    bool converged = false;
    for (int it = 0; it < kMaxIterations && !converged; ++it) {
        jtj.setZero();
        Vec jtr = Vec::Zero();
        rss = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            const double th = s.angle_deg[i] * kRadPerDeg, ph = (1.0 + p(5)) * th;
            const double sp = std::sin(ph), cp = std::cos(ph), s2 = std::sin(2 * ph), c2 = std::cos(2 * ph);
            Vec j;
            j << 1.0, sp, cp, s2, c2, th * (p(1) * cp - p(2) * sp + 2 * p(3) * c2 - 2 * p(4) * s2);
            const double r = s.output_v[i] - (p(0) + p(1) * sp + p(2) * cp + p(3) * s2 + p(4) * c2), w = weight(i);
            jtj.noalias() += w * j * j.transpose();
            jtr.noalias() += w * r * j;
            rss += w * r * r;
        }
        const Vec step = jtj.ldlt().solve(jtr);
        if (!step.allFinite()) break;
        p += step;
        if (!(std::fabs(p(5)) < kMaxAbsKappa)) break;
        converged = std::fabs(step(5)) < kStepTolerance;
    }
    if (!converged) {
        out.error = "Gauss-Newton did not converge on the scale in " + std::to_string(kMaxIterations) + " iterations";
        return out;
    }
    const double sigma2 = rss / static_cast<double>(n - 6);
    const double var = sigma2 * jtj.inverse()(5, 5);
    if (!(var >= 0.0)) {
        out.error = "the scale is not determined by this sweep";
        return out;
    }
    out.ok = true;
    out.kappa = p(5);
    out.kappa_u = std::sqrt(var);
    out.inclinometer_scale_error = -p(5) / (1.0 + p(5));
    out.inclinometer_scale_error_u = out.kappa_u / ((1.0 + p(5)) * (1.0 + p(5)));
    return out;
}

}  // namespace tiltbench::est
