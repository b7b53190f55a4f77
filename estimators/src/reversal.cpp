#include "tiltbench/estimators/reversal.hpp"

#include <cmath>

namespace tiltbench::est {

Reversal combine_reversal(double e1_deg, double u1_deg, double e2_deg, double u2_deg) {
    const double u = std::hypot(u1_deg, u2_deg) / 2.0;
    return {(e1_deg - e2_deg) / 2.0, u, (e1_deg + e2_deg) / 2.0, u};
}

}  // namespace tiltbench::est
