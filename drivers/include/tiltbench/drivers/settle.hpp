// The settling test every part shares (the engine's on a motorized fixture,
// the prompt fixture's on the operator's hand): a sliding window of the last
// `window_s` of readings, their standard deviation and least-squares drift.
//
//   deviation = sqrt( Σ (a_i − ā)² / (n − 1) )
//   drift     = | Σ (t_i − t̄)(a_i − ā) / Σ (t_i − t̄)² |
//
// (The deviation, not the range: the range of many readings grows with
// their number.) Times are compared with a tolerance: readings on an exact
// grid (every 0.02 s, a 0.2 s window) otherwise span 0.19999999999 s after
// rounding, forever — a window that never "covered" its length kept a run
// settling until its timeout.
#pragma once

#include <cmath>
#include <cstddef>
#include <deque>
#include <utility>

namespace tiltbench::drv {

class SettleWindow {
public:
    static constexpr double kTimeToleranceS = 1e-6;
    explicit SettleWindow(double window_s) : window_s_(window_s) {}

    // A reading; keeps the shortest tail of readings that still spans the window.
    void add(double time_s, double value) {
        w_.emplace_back(time_s, value);
        while (w_.size() > 2 && w_[1].first <= time_s - window_s_ + kTimeToleranceS) w_.pop_front();
    }
    void clear() { w_.clear(); }
    std::size_t size() const { return w_.size(); }
    // The readings cover the window's length.
    bool spans() const { return !w_.empty() && w_.back().first - w_.front().first + kTimeToleranceS >= window_s_; }

    double deviation() const {
        if (w_.size() < 2) return 0.0;
        const double ma = mean_value();
        double saa = 0;
        for (const auto& [t, a] : w_) saa += (a - ma) * (a - ma);
        return std::sqrt(saa / static_cast<double>(w_.size() - 1));
    }
    double drift_per_s() const {
        if (w_.size() < 2) return 0.0;
        double mt = 0;
        for (const auto& [t, a] : w_) mt += t / static_cast<double>(w_.size());
        const double ma = mean_value();
        double sxy = 0, sxx = 0;
        for (const auto& [t, a] : w_) {
            sxy += (t - mt) * (a - ma);
            sxx += (t - mt) * (t - mt);
        }
        return sxx > 0 ? std::fabs(sxy / sxx) : 0.0;
    }

private:
    double mean_value() const {
        double ma = 0;
        for (const auto& [t, a] : w_) ma += a / static_cast<double>(w_.size());
        return ma;
    }
    double window_s_;
    std::deque<std::pair<double, double>> w_;
};

}  // namespace tiltbench::drv
