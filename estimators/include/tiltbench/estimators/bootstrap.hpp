// Residual bootstrap for estimators that have no covariance of their own:
// fit the sine model, resample its residuals (with replacement, scaled by
// sqrt(N/(N−3)); standardised by σᵢ on weighted sweeps), add them back to
// the fitted curve and rerun the estimator. Seeded: the same seed gives the
// same replicates on every run.
#pragma once

#include <cstdint>

namespace tiltbench::est {

struct BootstrapOptions {
    int replicates = 200;      // 0: no uncertainty
    std::uint64_t seed = 1;
};

}  // namespace tiltbench::est
