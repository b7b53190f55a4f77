// Reversal: two sweeps of one device, the second turned 180° about its
// sensing axis on the fixture. The device's own tilt changes sign, the
// fixture's (and the inclinometer's zero offset) does not:
//
//     E₁ = e_device + e_fixture,   E₂ = −e_device + e_fixture
//     e_device  = (E₁ − E₂)/2,     e_fixture = (E₁ + E₂)/2,
//     u = sqrt(u₁² + u₂²)/2 for both (the sweeps are independent).
#pragma once

namespace tiltbench::est {

struct Reversal {
    double device_misalignment_deg;
    double device_uncertainty_deg;
    double fixture_offset_deg;
    double fixture_uncertainty_deg;
};

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg);

}  // namespace tiltbench::est
