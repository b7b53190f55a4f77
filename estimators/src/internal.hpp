// Internal: the estimators on a sweep whose sines and cosines are already
// computed, so that the suite computes them once for all.
#pragma once

#include "linear_model.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::est::detail {

Estimate sine_fit(const Sweep& sweep, const Trig& trig);
Estimate harmonic_fit(const Sweep& sweep, const Trig& trig, const HarmonicOptions& options);
Estimate analytical_fit(const Sweep& sweep, const Trig& trig, const AnalyticalOptions& options);
// analytical_fit's E on the sine fit `lin` (its sums, coefficients and σ̂²),
// B given in `options` or `b` from the flip points `flip`; none where
// analytical_fit would fail to converge. analytical_fit.cpp.
std::optional<double> analytical_fit_e_deg(const Sweep& sweep, const Trig& trig, const LinearFit<3>& lin,
                                           const AnalyticalOptions& options, const FlipSensitivity& flip, double b);
Crb cramer_rao(const Sweep& sweep, const Trig& trig, const CrbInput& input);
std::vector<Outlier> find_outliers(const Sweep& sweep, const Trig& trig, double threshold);
// Each ok estimate but harmonic_fit's gets its Nonlinearity (result.hpp) and a note; nonlinearity.cpp.
void add_nonlinearity(const Sweep& sweep, const Trig& trig, std::vector<Estimate>& estimates, const SuiteOptions& options);

}  // namespace tiltbench::est::detail
