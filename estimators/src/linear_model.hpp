// Internal: weighted linear least squares on the harmonic basis
// [1, sin θ, cos θ, sin 2θ, cos 2θ, sin 3θ, cos 3θ] (first K columns), shared
// by sine_fit, harmonic_fit, analytical_fit (start) and the bootstrap.
#pragma once

#include "tiltbench/core/format.hpp"
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <optional>
#include <vector>

#include "tiltbench/estimators/model.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est::detail {

struct Trig {
    std::vector<double> s, c;  // sin θᵢ, cos θᵢ
    explicit Trig(const Sweep& sweep) : s(sweep.size()), c(sweep.size()) {
        for (std::size_t i = 0; i < sweep.size(); ++i) {
            const double a = sweep.angle_deg[i] * kRadPerDeg;
            s[i] = std::sin(a);
            c[i] = std::cos(a);
        }
    }
};

template <int K>
Eigen::Matrix<double, K, 1> basis_row(double s, double c) {
    static_assert(K == 3 || K == 5 || K == 7);
    Eigen::Matrix<double, K, 1> row;
    row(0) = 1.0;
    row(1) = s;
    row(2) = c;
    if constexpr (K >= 5) {
        row(3) = 2.0 * s * c;        // sin 2θ
        row(4) = c * c - s * s;      // cos 2θ
    }
    if constexpr (K >= 7) {
        row(5) = s * (3.0 - 4.0 * s * s);  // sin 3θ
        row(6) = c * (4.0 * c * c - 3.0);  // cos 3θ
    }
    return row;
}

template <int K>
struct LinearFit {
    bool ok = false;
    double rcond = 0.0;
    Eigen::Matrix<double, K, 1> coef = Eigen::Matrix<double, K, 1>::Zero();
    Eigen::Matrix<double, K, K> cov = Eigen::Matrix<double, K, K>::Zero();  // σ̂²(DᵀWD)⁻¹
    Eigen::Matrix<double, K, K> ata = Eigen::Matrix<double, K, K>::Zero();  // DᵀWD
    Eigen::Matrix<double, K, 1> atb = Eigen::Matrix<double, K, 1>::Zero();  // DᵀWv
    double rss_weighted = 0.0;   // rᵀWr
    double rss_v2 = 0.0;         // rᵀr, V²
    double sigma2 = 0.0;         // rᵀWr / (N − K): V² unweighted, a scale factor weighted
    int dof = 0;
    double fitted(const Trig& t, std::size_t i) const { return basis_row<K>(t.s[i], t.c[i]).dot(coef); }
};

// Condition below which the normal equations say nothing useful.
inline constexpr double kMinRcond = 1e-12;

// 1 / (‖A‖₁ ‖A⁻¹‖₁), exact for the small matrices here.
template <class M>
double reciprocal_condition(const M& a, const M& inv) {
    const double na = a.cwiseAbs().colwise().sum().maxCoeff();
    const double ni = inv.cwiseAbs().colwise().sum().maxCoeff();
    return (na > 0.0 && ni > 0.0 && std::isfinite(ni)) ? 1.0 / (na * ni) : 0.0;
}

// DᵀWD (its upper triangle summed, then mirrored) and DᵀWv in one pass,
// over every point or the points `keep` (indices, the outlier test's). The
// sums are locals (a register each, unrolled: K is at most 7); summed into
// the matrices, every term would be a store the next point's loads wait on.
template <int K, bool Weighted>
void normal_equations(const Sweep& sweep, const Trig& t, const double* v, Eigen::Matrix<double, K, K>& ata,
                      Eigen::Matrix<double, K, 1>& atb, const std::vector<std::size_t>* keep = nullptr) {
    constexpr int kUpper = K * (K + 1) / 2;
    double sum[kUpper] = {}, rhs[K] = {};
    const double* sn = t.s.data();
    const double* cs = t.c.data();
    const std::size_t n = keep ? keep->size() : sweep.size();
    for (std::size_t j = 0; j < n; ++j) {
        const std::size_t i = keep ? (*keep)[j] : j;
        const Eigen::Matrix<double, K, 1> row = basis_row<K>(sn[i], cs[i]);
        double w = 1.0;
        if constexpr (Weighted) w = 1.0 / (sweep.sigma_v[i] * sweep.sigma_v[i]);
        int k = 0;
#pragma GCC unroll 7
        for (int a = 0; a < K; ++a) {
            const double wa = w * row(a);
            rhs[a] += wa * v[i];
#pragma GCC unroll 7
            for (int b = a; b < K; ++b) sum[k++] += wa * row(b);
        }
    }
    int k = 0;
    for (int a = 0; a < K; ++a) {
        atb(a) = rhs[a];
        for (int b = a; b < K; ++b) ata(a, b) = ata(b, a) = sum[k++];
    }
}

// The residuals' rᵀWr and rᵀr of the fit `coef`, in one pass.
template <int K, bool Weighted>
void residual_sums(const Sweep& sweep, const Trig& t, const double* v, const Eigen::Matrix<double, K, 1>& coef,
                   double& rss_weighted, double& rss_v2) {
    double rw = 0.0, r2 = 0.0;
    const double* sn = t.s.data();
    const double* cs = t.c.data();
    for (std::size_t i = 0; i < sweep.size(); ++i) {
        const double r = v[i] - basis_row<K>(sn[i], cs[i]).dot(coef);
        if constexpr (Weighted) rw += r * r / (sweep.sigma_v[i] * sweep.sigma_v[i]);
        r2 += r * r;
    }
    rss_weighted = Weighted ? rw : r2;
    rss_v2 = r2;
}

template <int K>
LinearFit<K> fit_harmonics(const Sweep& sweep, const Trig& t, const double* v) {
    using Vec = Eigen::Matrix<double, K, 1>;
    using Mat = Eigen::Matrix<double, K, K>;
    LinearFit<K> f;
    const std::size_t n = sweep.size();
    f.dof = static_cast<int>(n) - K;
    if (f.dof <= 0) return f;
    Mat ata;
    Vec atb;
    if (sweep.weighted())
        normal_equations<K, true>(sweep, t, v, ata, atb);
    else
        normal_equations<K, false>(sweep, t, v, ata, atb);
    const Eigen::LLT<Mat> llt(ata);
    if (llt.info() != Eigen::Success) return f;
    const Mat inv = llt.solve(Mat::Identity());
    f.rcond = reciprocal_condition(ata, inv);
    if (!(f.rcond > kMinRcond)) return f;
    f.coef = inv * atb;
    f.ata = ata;
    f.atb = atb;
    if (sweep.weighted())
        residual_sums<K, true>(sweep, t, v, f.coef, f.rss_weighted, f.rss_v2);
    else
        residual_sums<K, false>(sweep, t, v, f.coef, f.rss_weighted, f.rss_v2);
    f.sigma2 = f.rss_weighted / f.dof;
    f.cov = f.sigma2 * inv;
    f.ok = true;
    return f;
}

// The phase α = atan2(Q, P) of a fundamental and its standard uncertainty,
// from the 2×2 covariance of (P, Q) at rows/cols 1, 2.
struct Phase {
    double amplitude;       // hypot(P, Q)
    double amplitude_u;
    double phase_rad;       // atan2(Q, P)
    double phase_u_rad;
};

template <int K>
Phase fundamental_phase(const LinearFit<K>& f) {
    const double p = f.coef(1), q = f.coef(2);
    const double b2 = p * p + q * q;
    const double b = std::sqrt(b2);
    const Eigen::Vector2d g_phase(-q / b2, p / b2);   // ∂α/∂(P, Q)
    const Eigen::Vector2d g_amp(p / b, q / b);        // ∂B/∂(P, Q)
    const Eigen::Matrix2d c = f.cov.template block<2, 2>(1, 1);
    return {b, std::sqrt(std::max(0.0, g_amp.dot(c * g_amp))), std::atan2(q, p),
            std::sqrt(std::max(0.0, g_phase.dot(c * g_phase)))};
}

// The part of u(α) the angle readings alone put there. An error δθᵢ in the
// angle of point i moves its output by g'(θᵢ) δθᵢ (the fitted model's slope),
// which the fit turns into δα = Σ hᵢ δθᵢ, with
//     hᵢ = wᵢ (∂α/∂c)ᵀ (DᵀWD)⁻¹ dᵢ · g'(θᵢ),   Σ hᵢ = 1
// (a shift of every angle by δ is a shift of α by δ: the shifted model is in
// the basis). With independent angle errors of deviation σθᵢ,
//     u_θ(α)² = Σ hᵢ² σθᵢ².
// Every device swept with the same readings shares these δθᵢ: u_θ is the part
// of their errors that is common. None without the angles' deviations.
template <int K>
std::optional<double> angle_part_u_deg(const Sweep& sweep, const Trig& t, const LinearFit<K>& f) {
    using Vec = Eigen::Matrix<double, K, 1>;
    if (!f.ok || sweep.sigma_angle_deg.size() != sweep.size()) return std::nullopt;
    const double p = f.coef(1), q = f.coef(2), b2 = p * p + q * q;
    if (!(b2 > 0.0)) return std::nullopt;
    Vec d_alpha = Vec::Zero();  // ∂α/∂c
    d_alpha(1) = -q / b2;
    d_alpha(2) = p / b2;
    const Vec k = f.ata.inverse() * d_alpha;
    double sum = 0.0;
    for (std::size_t i = 0; i < sweep.size(); ++i) {
        const double si = t.s[i], ci = t.c[i];
        Vec slope_row = Vec::Zero();  // d/dθ of the basis row
        slope_row(1) = ci;
        slope_row(2) = -si;
        if constexpr (K >= 5) {
            slope_row(3) = 2.0 * (ci * ci - si * si);
            slope_row(4) = -4.0 * si * ci;
        }
        if constexpr (K >= 7) {
            slope_row(5) = 3.0 * ci * (4.0 * ci * ci - 3.0);
            slope_row(6) = -3.0 * si * (3.0 - 4.0 * si * si);
        }
        const double w = sweep.weighted() ? 1.0 / (sweep.sigma_v[i] * sweep.sigma_v[i]) : 1.0;
        const double h = w * basis_row<K>(si, ci).dot(k) * slope_row.dot(f.coef);
        sum += h * h * sweep.sigma_angle_deg[i] * sweep.sigma_angle_deg[i];
    }
    return std::sqrt(sum);
}

// A u(E) from σ̂ on `dof` residual degrees of freedom: (Ê − E)/u follows
// Student's t, not the normal law, so ±u covers less than 68 % when the
// points are few.
//
// P(|T| ≤ t) for integer ν (Abramowitz & Stegun 26.7.3–4), θ = atan(t/√ν):
//   ν odd:  (2/π)[θ + sin θ (cos θ + (2/3) cos³θ + … + (2·4⋯(ν−3))/(1·3⋯(ν−2)) cos^(ν−2) θ)]
//   ν even: sin θ [1 + (1/2) cos²θ + … + (1·3⋯(ν−3))/(2·4⋯(ν−2)) cos^(ν−2) θ]
inline double student_t_central(double t, int nu) {
    const double th = std::atan(t / std::sqrt(static_cast<double>(nu))), c = std::cos(th), sn = std::sin(th);
    double term = 1.0, sum = 0.0;
    if (nu % 2 == 1) {
        if (nu == 1) return 2.0 * th / kPi;
        term = c;
        sum = c;
        for (int k = 3; k <= nu - 2; k += 2) sum += term *= c * c * (k - 1) / k;
        return 2.0 / kPi * (th + sn * sum);
    }
    sum = 1.0;
    for (int k = 2; k <= nu - 2; k += 2) sum += term *= c * c * (k - 1) / k;
    return sn * sum;
}

// The two-sided 95 % factor t(0.975; ν): bisection on the exact law below 30
// degrees of freedom; above, its Cornish–Fisher series in 1/ν (A&S 26.7.5,
// within 1e-6 there): t ≈ z + (z³ + z)/(4ν) + (5z⁵ + 16z³ + 3z)/(96ν²)
//                          + (3z⁷ + 19z⁵ + 17z³ − 15z)/(384ν³).
inline double student_t_975(int dof) {
    constexpr double z = 1.959963984540054;
    if (dof >= 30) {
        const double v = dof, z2 = z * z, z3 = z2 * z, z5 = z3 * z2, z7 = z5 * z2;
        return z + (z3 + z) / (4 * v) + (5 * z5 + 16 * z3 + 3 * z) / (96 * v * v) +
               (3 * z7 + 19 * z5 + 17 * z3 - 15 * z) / (384 * v * v * v);
    }
    double lo = z, hi = 20.0;  // t(0.975; 1) = 12.7
    for (int i = 0; i < 60; ++i) {
        const double mid = 0.5 * (lo + hi);
        (student_t_central(mid, dof) < 0.95 ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
}

// Below this many residual degrees of freedom the 95 % factor is noted.
inline constexpr int kFewDof = 30;

// The degrees of freedom and the 95 % coverage factor with the estimate, and
// a note when they are few enough to matter.
inline void add_degrees_of_freedom(Estimate& e, int dof) {
    if (dof < 1) return;
    const double k95 = student_t_975(dof);
    if (!e.fit) e.fit = FitDiagnostics{};
    e.fit->residual_dof = dof;
    e.fit->coverage_factor_95 = k95;
    if (dof < kFewDof) {
        std::string buf;
        buf = strformat("u(E) rests on %d residual degrees of freedom: a 95 %% interval is +/-%.2f u (Student t), "
                      "not +/-1.96 u",
                      dof, k95);
        e.notes.push_back(buf);
    }
}

}  // namespace tiltbench::est::detail
