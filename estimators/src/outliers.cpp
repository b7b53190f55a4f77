// Outliers by externally studentised residuals (suite.hpp, find_outliers).
#include <algorithm>
#include <cmath>

#include "internal.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::est {

namespace {

// The worst point of the model with K columns fitted to the points `keep`: its index into `keep`, t and residual.
template <int K>
std::optional<Outlier> worst_point(const Sweep& s, const detail::Trig& t, const std::vector<std::size_t>& keep) {
    using Vec = Eigen::Matrix<double, K, 1>;
    using Mat = Eigen::Matrix<double, K, K>;
    const std::size_t n = keep.size();
    if (n < static_cast<std::size_t>(K) + 3) return std::nullopt;
    const bool weighted = s.weighted();
    const auto weight = [&](std::size_t i) { return weighted ? 1.0 / (s.sigma_v[i] * s.sigma_v[i]) : 1.0; };
    Mat ata;
    Vec atb;
    if (weighted)
        detail::normal_equations<K, true>(s, t, s.output_v.data(), ata, atb, &keep);
    else
        detail::normal_equations<K, false>(s, t, s.output_v.data(), ata, atb, &keep);
    const Eigen::LLT<Mat> llt(ata);
    if (llt.info() != Eigen::Success) return std::nullopt;
    const Mat inv = llt.solve(Mat::Identity());
    if (!(detail::reciprocal_condition(ata, inv) > detail::kMinRcond)) return std::nullopt;
    const Vec coef = inv * atb;
    // The leverage hᵢ = wᵢ dᵢᵀ(DᵀWD)⁻¹dᵢ by the symmetric form: the diagonal, twice the upper triangle.
    double q[K * (K + 1) / 2];
    for (int a = 0, k = 0; a < K; ++a)
        for (int b = a; b < K; ++b) q[k++] = (a == b ? 1.0 : 2.0) * inv(a, b);
    double rss = 0.0;
    std::vector<double> r(n), h(n);
    for (std::size_t j = 0; j < n; ++j) {
        const std::size_t i = keep[j];
        const Vec row = detail::basis_row<K>(t.s[i], t.c[i]);
        double quad = 0.0;
        int k = 0;
#pragma GCC unroll 7
        for (int a = 0; a < K; ++a)
#pragma GCC unroll 7
            for (int b = a; b < K; ++b) quad += q[k++] * row(a) * row(b);
        const double w = weight(i);
        r[j] = s.output_v[i] - row.dot(coef);
        h[j] = w * quad;
        rss += w * r[j] * r[j];
    }
    const double dof = static_cast<double>(n) - K - 1;
    std::optional<Outlier> worst;
    for (std::size_t k = 0; k < n; ++k) {
        const std::size_t i = keep[k];
        const double one_minus_h = 1.0 - h[k];
        if (!(one_minus_h > 1e-9)) continue;  // a point the model passes through: no test of it
        const double s2 = (rss - weight(i) * r[k] * r[k] / one_minus_h) / dof;
        if (!(s2 > 0.0)) continue;
        const double ti = r[k] * std::sqrt(weight(i)) / std::sqrt(s2 * one_minus_h);
        if (!worst || std::fabs(ti) > std::fabs(worst->studentised)) worst = Outlier{k, s.angle_deg[i], r[k] / one_minus_h, ti};
    }
    return worst;
}

}  // namespace

std::vector<Outlier> find_outliers(const Sweep& s, double threshold) { return detail::find_outliers(s, detail::Trig(s), threshold); }

std::vector<Outlier> detail::find_outliers(const Sweep& s, const detail::Trig& t, double threshold) {
    std::vector<Outlier> out;
    if (!(threshold > 0.0) || s.size() < kMinPoints) return out;
    const bool harmonic = s.arc_deg() >= kHarmonicMinArcDeg;
    std::vector<std::size_t> keep(s.size());
    for (std::size_t i = 0; i < s.size(); ++i) keep[i] = i;
    const std::size_t most = s.size() / 10;
    while (out.size() < most) {
        const auto w = harmonic ? worst_point<5>(s, t, keep) : worst_point<3>(s, t, keep);
        if (!w || !(std::fabs(w->studentised) > threshold)) break;
        Outlier o = *w;
        o.index = keep[w->index];
        keep.erase(keep.begin() + static_cast<std::ptrdiff_t>(w->index));
        out.push_back(o);
    }
    return out;
}

}  // namespace tiltbench::est
