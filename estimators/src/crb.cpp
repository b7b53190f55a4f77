#include "tiltbench/estimators/crb.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <limits>

#include "internal.hpp"
#include "tiltbench/estimators/model.hpp"

namespace tiltbench::est {

Crb detail::cramer_rao(const Sweep& s, const detail::Trig& t, const CrbInput& in) {
    if (!(in.noise_v > 0.0)) return {0.0, 0.0};
    Eigen::Matrix3d f = Eigen::Matrix3d::Zero();
    const double beta = (s.nominal_phase_deg + in.misalignment_deg) * kRadPerDeg;
    const double sb = std::sin(beta), cb = std::cos(beta);
    for (std::size_t i = 0; i < s.size(); ++i) {
        // sin and cos of θᵢ + β by the angle sum
        const double sn = t.s[i] * cb + t.c[i] * sb, cs = t.c[i] * cb - t.s[i] * sb;
        const Eigen::Vector3d g(1.0, sn, in.sensitivity_v_per_g * cs);
        const double sigma = s.weighted() ? in.noise_v * s.sigma_v[i] : in.noise_v;
        f.noalias() += g * g.transpose() / (sigma * sigma);
    }
    Crb out{std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
    const Eigen::LLT<Eigen::Matrix3d> full(f);
    if (full.info() == Eigen::Success) {
        const Eigen::Matrix3d inv = full.solve(Eigen::Matrix3d::Identity());
        if (detail::reciprocal_condition(f, inv) > detail::kMinRcond) out.crb_deg = std::sqrt(inv(2, 2)) * kDegPerRad;
    }
    Eigen::Matrix2d known;
    known << f(0, 0), f(0, 2), f(2, 0), f(2, 2);
    const double det = known.determinant();
    if (det > 0.0) out.crb_known_b_deg = std::sqrt(known(0, 0) / det) * kDegPerRad;
    return out;
}

Crb cramer_rao(const Sweep& s, const CrbInput& in) { return detail::cramer_rao(s, detail::Trig(s), in); }

}  // namespace tiltbench::est
