// Reversal: two sweeps of one device, the second turned 180° about its
// sensing axis on the fixture. The device's own tilt changes sign, the
// fixture's (and the inclinometer's zero offset) does not:
//
//     E₁ = e_device + e_fixture,   E₂ = −e_device + e_fixture
//     e_device  = (E₁ − E₂)/2,     e_fixture = (E₁ + E₂)/2,
//     u = sqrt(u₁² + u₂²)/2 for both (the sweeps are independent).
#pragma once

#include <vector>

namespace tiltbench::est {

struct Reversal {
    double device_misalignment_deg;
    double device_uncertainty_deg;
    double fixture_offset_deg;
    double fixture_uncertainty_deg;
};

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg);

// One pair of runs measures one fixture: every device's offset f_i must agree.
// The pair's offset is their weighted mean, with weights w_i = 1/u_i²,
//     f̄ = Σ w_i f_i / Σ w_i,   u(f̄) = (Σ w_i)^−½,
// and their scatter about it  χ² = Σ w_i (f_i − f̄)²  on n − 1 degrees of
// freedom. p = P(χ²_{n−1} ≥ χ²) below kPairConsistencyP: the devices disagree
// (one was mis-mounted or moved between the runs) and the pair is
// inconsistent. One device: no test (p = 1).
inline constexpr double kPairConsistencyP = 0.01;

struct PairOffset {
    double fixture_offset_deg = 0.0, fixture_uncertainty_deg = 0.0;
    double chi2 = 0.0, p_value = 1.0;
    int dof = 0;
    bool consistent = true;
};

PairOffset pair_fixture_offset(const std::vector<Reversal>& devices);

// Four orientations: E_x from the 0/180 pair, E_y from the 90/270 pair
// (docs/metrology.md). Independent sweeps, so cov(E_x, E_y) = 0, and to first
// order, with |E| = √(E_x² + E_y²) and α = atan2(E_y, E_x):
//     u²(|E|) = (E_x² u_x² + E_y² u_y²) / |E|²
//     u²(α)   = (E_y² u_x² + E_x² u_y²) / |E|⁴            (rad²)
//     cov(|E|, α) = E_x E_y (u_y² − u_x²) / |E|³           (deg · rad)
// Linearisation holds for |E| ≫ u; near |E| ≈ u the magnitude is
// Rice-distributed (biased up by about u²/2|E|) and the direction is barely
// defined: `resolved` says |E| > 3 u(|E|).
struct MisalignmentVector {
    double ex_deg = 0, ex_u_deg = 0, ey_deg = 0, ey_u_deg = 0;
    double magnitude_deg = 0, magnitude_u_deg = 0;
    double direction_deg = 0, direction_u_deg = 0;  // from the device's x axis towards y
    double cov_magnitude_direction_deg2 = 0;        // cov(|E|, α), deg²
    bool resolved = false;
};

MisalignmentVector misalignment_vector(double ex_deg, double ex_u_deg, double ey_deg, double ey_u_deg);

}  // namespace tiltbench::est
