// Test and benchmark helper: sweeps made from the one sensor model.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>

#include "tiltbench/estimators/model.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::synth {

// The paper's conditions: −110…+90 deg in 1 deg steps, B = 0.1 V/g, σ = 2 mV.
inline constexpr double kPaperFromDeg = -110.0;
inline constexpr double kPaperToDeg = 90.0;
inline constexpr double kPaperStepDeg = 1.0;
inline constexpr double kPaperNoiseV = 0.002;

inline est::SensorModel paper_sensor(double misalignment_deg = 0.42, double phase_deg = 0.0) {
    est::SensorModel m;
    m.offset_v = 2.09;
    m.sensitivity_v_per_g = 0.1;
    m.misalignment_deg = misalignment_deg;
    m.nominal_phase_deg = phase_deg;
    return m;
}

inline est::Channel synth_channel(const est::SensorModel& m, double from_deg = kPaperFromDeg,
                                  double to_deg = kPaperToDeg, double step_deg = kPaperStepDeg,
                                  double noise_v = 0.0, std::uint64_t seed = 1) {
    est::Channel c;
    c.nominal_phase_deg = m.nominal_phase_deg;
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> noise(0.0, 1.0);
    const int n = static_cast<int>(std::lround((to_deg - from_deg) / step_deg)) + 1;
    for (int i = 0; i < n; ++i) {
        const double a = from_deg + i * step_deg;
        c.angle_deg.push_back(a);
        c.output_v.push_back(est::model_output_v(m, a) + (noise_v > 0.0 ? noise_v * noise(rng) : 0.0));
    }
    return c;
}

inline est::Sweep prepared(const est::Channel& c) { return *est::prepare_sweep(c).sweep; }

}  // namespace tiltbench::synth
