#include "tiltbench/estimators/model.hpp"

#include <cmath>

namespace tiltbench::est {

double model_output_v(const SensorModel& m, double angle_deg) {
    const double g = std::sin((angle_deg + m.nominal_phase_deg + m.misalignment_deg) * kRadPerDeg);
    return m.offset_v + m.sensitivity_v_per_g * (g + m.k2_per_g * g * g + m.k3_per_g2 * g * g * g);
}

}  // namespace tiltbench::est
