// Cramér–Rao lower bound of E for a sweep's angles and noise.
//
// Model V = A + B sin(θ+φ0+E) + noise, parameters (A, B, E). The gradient of
// the model per point is gᵢ = [1, sin(θᵢ+φ0+E), B cos(θᵢ+φ0+E)] (E in rad),
// the Fisher information F = Σ gᵢgᵢᵀ / σᵢ², and
//
//     crb(E) = sqrt((F⁻¹)_EE)            (unknown A and B: the fair bound for sine_fit)
//     crb_known_b(E) = sqrt((F₂⁻¹)_EE)   (B known, F₂ the (A, E) block: analytical_fit's)
#pragma once

#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct CrbInput {
    double sensitivity_v_per_g = 0.1;
    double misalignment_deg = 0.0;
    double noise_v = 0.0;  // σ of one point; on a weighted sweep the scale of its σᵢ
};

struct Crb {
    double crb_deg = 0.0;
    double crb_known_b_deg = 0.0;
};

Crb cramer_rao(const Sweep& sweep, const CrbInput& input);

}  // namespace tiltbench::est
