#include "tiltbench/estimators/budget.hpp"

#include <cmath>

#include "linear_model.hpp"

namespace tiltbench::est {

std::optional<double> welch_satterthwaite(const std::vector<std::pair<double, std::optional<double>>>& u_dof) {
    double u2 = 0.0, denom = 0.0;
    for (const auto& [u, dof] : u_dof) {
        u2 += u * u;
        if (dof && *dof > 0.0) denom += std::pow(u, 4) / *dof;
    }
    if (!(denom > 0.0)) return std::nullopt;
    return u2 * u2 / denom;
}

Budget combine_budget(std::vector<BudgetTerm> terms) {
    Budget b;
    std::vector<std::pair<double, std::optional<double>>> parts;
    double u2 = 0.0;
    for (const auto& t : terms) {
        const double c = t.sensitivity * t.u_deg;
        u2 += c * c;
        parts.emplace_back(std::fabs(c), t.dof);
    }
    b.terms = std::move(terms);
    b.combined_u_deg = std::sqrt(u2);
    b.effective_dof = welch_satterthwaite(parts);
    // t(0.975; ν) for the whole degrees of freedom below ν_eff (the GUM's
    // rounding down, G.4.1); 1.96 from 10^6 on.
    if (b.effective_dof && *b.effective_dof < 1e6)
        b.coverage_factor = detail::student_t_975(std::max(1, static_cast<int>(std::floor(*b.effective_dof))));
    b.expanded_u_deg = b.coverage_factor * b.combined_u_deg;
    return b;
}

}  // namespace tiltbench::est
