// An uncertainty budget as the GUM (JCGM 100:2008) writes one: each term's
// standard uncertainty uᵢ, its sensitivity cᵢ and degrees of freedom νᵢ
// (type A: from the fit's residuals; type B: from a certificate or a
// rectangular bound, taken as exact, ν = ∞), combined as
//     u_c = √(Σ (cᵢ uᵢ)²),
// the effective degrees of freedom by Welch–Satterthwaite
//     ν_eff = u_c⁴ / Σ (cᵢ uᵢ)⁴ / νᵢ,
// and the expanded uncertainty U = k u_c with k = t(0.975; ν_eff), the
// two-sided 95 % point of Student's t (1.96 when ν_eff is infinite).
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace tiltbench::est {

struct BudgetTerm {
    std::string name;    // "fit (type A)", "inclinometer calibration", ...
    char type = 'B';     // 'A' or 'B'
    double u_deg = 0.0;  // its standard uncertainty
    double sensitivity = 1.0;
    std::optional<double> dof;  // unset: infinite
    std::string basis;          // where it comes from ("certificate U = 0.02 deg, k = 2", "resolution/sqrt(12)")
};

struct Budget {
    std::vector<BudgetTerm> terms;
    double combined_u_deg = 0.0;
    std::optional<double> effective_dof;  // unset: infinite
    double coverage_factor = 1.959963984540054;
    double expanded_u_deg = 0.0;  // k · u_c, about 95 % coverage
};

Budget combine_budget(std::vector<BudgetTerm> terms);

// Welch–Satterthwaite for u = √(Σ uᵢ²) of terms with νᵢ degrees of freedom
// (unset: infinite); unset when all are infinite.
std::optional<double> welch_satterthwaite(const std::vector<std::pair<double, std::optional<double>>>& u_dof);

}  // namespace tiltbench::est
