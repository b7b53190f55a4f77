// Every estimator on one channel, with the noise estimate and the CRB, and
// each estimator's efficiency (crb / uncertainty)².
#pragma once

#include <optional>
#include <vector>

#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/bootstrap.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct SuiteOptions {
    AnalyticalOptions analytical;
    HarmonicOptions harmonic;
    DerivativeOptions derivative;
    BootstrapOptions bootstrap;
};

struct ChannelAnalysis {
    // Set when the channel as a whole is unusable (e.g. a flat signal):
    // then estimates may be empty.
    std::optional<InputError> input_error;
    double noise_v = kNaN;        // residual σ of the richest linear model fitted
    Crb crb{kNaN, kNaN};
    std::vector<Estimate> estimates;  // in DESIGN.md order
    std::vector<std::string> notes;

    const Estimate* find(const std::string& name) const {
        for (const auto& e : estimates)
            if (e.estimator == name) return &e;
        return nullptr;
    }
};

ChannelAnalysis analyze_channel(const Sweep& sweep, const SuiteOptions& options = {});

}  // namespace tiltbench::est
