#include "tiltbench/estimators/reversal.hpp"

#include <algorithm>
#include <cmath>

#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg, double angle_u1_deg,
                          double angle_u2_deg) {
    const double u = std::hypot(u1_deg, u2_deg) / 2.0;
    const double c = std::min(std::hypot(angle_u1_deg, angle_u2_deg) / 2.0, u);
    return {(e1_deg - e2_deg) / 2.0, u, (e1_deg + e2_deg) / 2.0, u, std::isfinite(c) ? c : 0.0};
}

PairOffset pair_fixture_offset(const std::vector<Reversal>& devices) {
    PairOffset out;
    // The sums of Σ⁻¹'s two parts: D⁻¹ and the rank-one correction.
    double s1 = 0.0, sc = 0.0, scc = 0.0, sf = 0.0, scf = 0.0;
    std::vector<double> d(devices.size());
    for (std::size_t i = 0; i < devices.size(); ++i) {
        const double u = devices[i].fixture_uncertainty_deg, c = devices[i].fixture_shared_u_deg;
        d[i] = std::max(u * u - c * c, 1e-6 * u * u);  // a device all shared still has a variance of its own
        s1 += 1.0 / d[i];
        sc += c / d[i];
        scc += c * c / d[i];
        sf += devices[i].fixture_offset_deg / d[i];
        scf += c * devices[i].fixture_offset_deg / d[i];
        out.shared_u_deg = std::max(out.shared_u_deg, c);
    }
    const double one_inv_one = s1 - sc * sc / (1.0 + scc);
    if (!(one_inv_one > 0.0) || !std::isfinite(one_inv_one)) return out;
    out.fixture_offset_deg = (sf - sc * scf / (1.0 + scc)) / one_inv_one;
    out.fixture_uncertainty_deg = 1.0 / std::sqrt(one_inv_one);
    double srr = 0.0, scr = 0.0;
    for (std::size_t i = 0; i < devices.size(); ++i) {
        const double r = devices[i].fixture_offset_deg - out.fixture_offset_deg;
        srr += r * r / d[i];
        scr += devices[i].fixture_shared_u_deg * r / d[i];
    }
    out.chi2 = std::max(0.0, srr - scr * scr / (1.0 + scc));
    out.dof = static_cast<int>(devices.size()) - 1;
    out.p_value = chi2_upper_p(out.chi2, out.dof);
    out.consistent = out.p_value >= kPairConsistencyP;
    return out;
}

MisalignmentVector misalignment_vector(double ex, double ux, double ey, double uy) {
    constexpr double kDegPerRad = 57.29577951308232;
    MisalignmentVector v{ex, ux, ey, uy};
    const double m2 = ex * ex + ey * ey;
    v.magnitude_deg = std::sqrt(m2);
    v.direction_deg = std::atan2(ey, ex) * kDegPerRad;
    if (m2 > 0.0) {
        v.magnitude_u_deg = std::sqrt((ex * ex * ux * ux + ey * ey * uy * uy) / m2);
        // dα = (E_x dE_y − E_y dE_x)/|E|², in rad (E and dE both in deg); shown in deg.
        v.direction_u_deg = std::sqrt(ey * ey * ux * ux + ex * ex * uy * uy) / m2 * kDegPerRad;
        v.cov_magnitude_direction_deg2 = ex * ey * (uy * uy - ux * ux) / (m2 * v.magnitude_deg) * kDegPerRad;
    } else {
        v.magnitude_u_deg = std::hypot(ux, uy) / std::sqrt(2.0);
        v.direction_u_deg = 180.0 / std::sqrt(3.0);  // any direction: uniform over ±180°
    }
    v.resolved = v.magnitude_deg > 3.0 * v.magnitude_u_deg;
    return v;
}

}  // namespace tiltbench::est
