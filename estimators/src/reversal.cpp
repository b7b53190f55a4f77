#include "tiltbench/estimators/reversal.hpp"

#include <cmath>

#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg) {
    const double u = std::hypot(u1_deg, u2_deg) / 2.0;
    return {(e1_deg - e2_deg) / 2.0, u, (e1_deg + e2_deg) / 2.0, u};
}

PairOffset pair_fixture_offset(const std::vector<Reversal>& devices) {
    PairOffset out;
    double sw = 0.0, swf = 0.0;
    for (const auto& d : devices) {
        const double w = 1.0 / (d.fixture_uncertainty_deg * d.fixture_uncertainty_deg);
        sw += w;
        swf += w * d.fixture_offset_deg;
    }
    if (!(sw > 0.0) || !std::isfinite(sw)) return out;
    out.fixture_offset_deg = swf / sw;
    out.fixture_uncertainty_deg = 1.0 / std::sqrt(sw);
    for (const auto& d : devices) {
        const double r = (d.fixture_offset_deg - out.fixture_offset_deg) / d.fixture_uncertainty_deg;
        out.chi2 += r * r;
    }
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
