// Reversal: two sweeps of one device, the second turned 180° about its
// sensing axis on the fixture. The device's own tilt changes sign, the
// fixture's (and the inclinometer's zero offset) does not:
//
//     E₁ = e_device + e_fixture,   E₂ = −e_device + e_fixture
//     e_device  = (E₁ − E₂)/2,     e_fixture = (E₁ + E₂)/2,
//     u = sqrt(u₁² + u₂²)/2 for both (the sweeps are independent).
//
// Of each sweep's u, the part a₁, a₂ from the angle readings (the fits'
// angle_uncertainty_deg) is the same for every device swept with them, so
// the devices' offsets share  c = sqrt(a₁² + a₂²)/2.
#pragma once

#include <vector>

namespace tiltbench::est {

struct Reversal {
    double device_misalignment_deg;
    double device_uncertainty_deg;
    double fixture_offset_deg;
    double fixture_uncertainty_deg;
    double fixture_shared_u_deg = 0.0;  // c: the part of fixture_uncertainty_deg common to the pair's devices
};

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg, double angle_u1_deg = 0.0,
                          double angle_u2_deg = 0.0);

// One pair of runs measures one fixture: every device's offset f_i must agree.
// The devices are swept with the same angle readings, so their errors share a
// part cᵢ (Reversal::fixture_shared_u_deg), taken as fully correlated:
//     Σ = D + c cᵀ,   D = diag(uᵢ² − cᵢ²).
// The pair's offset is the generalised least-squares mean, and its scatter
// the chi-squared on n − 1 degrees of freedom:
//     f̄ = 1ᵀΣ⁻¹f / 1ᵀΣ⁻¹1,   u(f̄)² = 1 / 1ᵀΣ⁻¹1,   χ² = rᵀΣ⁻¹r, r = f − f̄,
// with Σ⁻¹ = D⁻¹ − D⁻¹c cᵀD⁻¹ / (1 + cᵀD⁻¹c) (Sherman–Morrison). With c = 0
// it is the weighted mean (wᵢ = 1/uᵢ²), u(f̄) = (Σ wᵢ)^−½; with c > 0 no
// number of devices brings u(f̄) below the shared part. p = P(χ²_{n−1} ≥ χ²)
// below kPairConsistencyP: the devices disagree (one was mis-mounted or moved
// between the runs) and the pair is inconsistent. One device: no test (p = 1).
inline constexpr double kPairConsistencyP = 0.01;

struct PairOffset {
    double fixture_offset_deg = 0.0, fixture_uncertainty_deg = 0.0;
    double shared_u_deg = 0.0;  // the largest device's c: the floor of u(f̄)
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
