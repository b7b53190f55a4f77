// A device's determination from its evidence (determination.hpp).
#include "tiltbench/daemon/determination.hpp"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "tiltbench/core/format.hpp"

namespace tiltbench::daemon::determination {

using db::DeterminationKind;
using db::DeterminationState;
using nlohmann::json;

namespace {

double normal_cdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

std::string deg(double v) { return strformat("%+.3f deg", v); }

const char* axis_name(int orientation_deg) { return orientation_deg % 180 == 0 ? "0/180" : "90/270"; }

// The orientations still to sweep, as text: "90, 180, 270".
std::string list_text(const std::vector<int>& v) {
    std::string out;
    for (int o : v) out += (out.empty() ? "" : ", ") + std::to_string(o);
    return out;
}

// Why a piece of evidence cannot be judged, or "" when it can.
std::string unusable(const Evidence& e) {
    if (!e.value_deg) return e.error.empty() ? e.estimator + " has no value" : e.error;
    if (!e.informative)
        return e.estimator + " is uninformative on this sweep (its u(E) is no better than a guess over its zone)";
    if (!e.pair_inconsistent) return "";
    if (e.suspect)
        return strformat("its %s offset disagrees with the pair's other devices (z = %+.1f; %s): it was mis-mounted or "
                         "moved between the runs: remount it and repeat the pair",
                         axis_name(e.orientation_deg), e.z.value_or(0.0), e.pair_text.c_str());
    if (!e.rest_consistent) {
        std::string who;
        for (const auto& s : e.suspects) who += (who.empty() ? "" : ", ") + s;
        return "the " + std::string(axis_name(e.orientation_deg)) + " reversal pair is inconsistent (" + e.pair_text +
               ") and no one device explains it" + (who.empty() ? "" : " (furthest: " + who + ")") + ": repeat the pair";
    }
    return "";
}

// A value as the quantity it measures: a single sweep at ψ sees E_ψ = E_x cos ψ + E_y sin ψ, so
// at 180 the sign of E is undone, at 270 that of E_y; a pair gives E_x (0/180) or E_y (90/270).
double component_of(const Evidence& e, bool single) {
    const double v = *e.value_deg;
    return single && (e.orientation_deg == 180 || e.orientation_deg == 270) ? -v : v;
}

struct Judged {
    double value = 0, u = 0, U = 0, k = 2;
    bool one_sided = false;
};

db::Determination base(const Inputs& in, DeterminationKind kind, db::Quantity q) {
    db::Determination d;
    d.device_id = in.device_id;
    d.lot_id = in.lot_id;
    d.run_id = in.run_id;
    d.part_number = in.part_number;
    d.kind = kind;
    d.quantity = q;
    d.rule = in.limit ? in.limit->verdict_rule : "none";
    if (in.limit) d.limit_deg = in.limit->max_abs_misalignment_deg;
    return d;
}

void put_value(db::Determination& d, const Judged& j) {
    d.value_deg = j.value;
    d.u_deg = j.u;
    d.expanded_u_deg = j.U;
    d.k = j.k;
}

// The rule's state, then the retest check: far from the previous decided value, an engineer decides.
void judge(db::Determination& d, const Judged& j, const Inputs& in, json& detail) {
    put_value(d, j);
    if (!in.limit) {
        d.state = DeterminationState::no_verdict;
        d.reason = "swept without a verdict (\"verdict\": false): not judged against a limit";
        return;
    }
    const auto dec = decide(j.value, j.u, j.U, in.limit->max_abs_misalignment_deg, in.limit->verdict_rule, j.one_sided);
    d.state = dec.state;
    d.reason = dec.reason;
    d.false_accept_probability = dec.false_accept_probability;
    if (!in.previous || !in.previous->value_deg || !in.previous->u_deg) return;
    const auto& p = *in.previous;
    const double combined = std::hypot(j.u, *p.u_deg);
    const double diff = j.value - *p.value_deg;
    if (!(std::fabs(diff) > kRetestSigmas * combined)) return;
    detail["review"] = {{"rule_state", db::to_string(dec.state)},
                        {"previous_determination", p.id},
                        {"previous_value_deg", *p.value_deg},
                        {"previous_u_deg", *p.u_deg},
                        {"difference_deg", diff},
                        {"combined_u_deg", combined}};
    d.state = DeterminationState::review;
    d.false_accept_probability.reset();
    d.reason = strformat("a retest: %s %s (u %.3f) differs from determination %lld's %s (u %.3f) by %.3f deg, more than "
                         "%.0f combined u (%.3f deg): an engineer must accept or reject it",
                         db::to_string(d.quantity), deg(j.value).c_str(), j.u, static_cast<long long>(p.id),
                         deg(*p.value_deg).c_str(), *p.u_deg, std::fabs(diff), kRetestSigmas, combined);
}

json evidence_json(const Evidence& e) {
    json j = {{"sweep_id", e.sweep_id}, {"estimator", e.estimator}, {"orientation_deg", e.orientation_deg}};
    if (e.value_deg) j["value_deg"] = *e.value_deg;
    j["u_deg"] = e.u_deg;
    j["expanded_u_deg"] = e.expanded_u_deg;
    if (e.pair_inconsistent) j["pair"] = {{"consistent", false}, {"suspect", e.suspect}, {"z", e.z ? json(*e.z) : json(nullptr)}};
    return j;
}

db::Determination pending(const Inputs& in, DeterminationKind kind, db::Quantity q, std::string reason,
                          std::vector<std::int64_t> sweeps, std::int64_t sweep_id) {
    auto d = base(in, kind, q);
    d.state = DeterminationState::pending;
    d.reason = std::move(reason);
    d.sweep_ids = std::move(sweeps);
    d.sweep_id = sweep_id;
    return d;
}

db::Determination no_verdict(db::Determination d, std::string reason) {
    d.state = DeterminationState::no_verdict;
    d.reason = std::move(reason);
    return d;
}

// A single sweep, or one pair: the part's E (or E_y from 90/270) judged by its rule.
db::Determination one_axis(const Inputs& in, const Evidence& e, bool single) {
    const bool y = e.orientation_deg % 180 != 0;
    auto d = base(in, single ? DeterminationKind::single : DeterminationKind::reversal, y ? db::Quantity::E_y : db::Quantity::E);
    d.sweep_ids = e.sweeps;
    d.sweep_id = e.sweep_id;
    d.estimator = e.estimator;
    json detail = {{"evidence", json::array({evidence_json(e)})}};
    if (single && e.orientation_deg != 0)
        detail["orientation_note"] = strformat("swept at %d deg: it measures %s%s", e.orientation_deg,
                                               e.orientation_deg >= 180 ? "minus " : "", y ? "E_y" : "E");
    if (const auto why = unusable(e); !why.empty()) {
        d = no_verdict(d, why);
    } else {
        judge(d, {component_of(e, single), e.u_deg, e.expanded_u_deg, e.k, false}, in, detail);
        if (e.pair_inconsistent) detail["pair_note"] = "the pair is inconsistent only through its suspects; without them it agrees";
        if (y && in.limit && in.limit->quantity == config::Quantity::E && d.state != DeterminationState::review) {
            d = no_verdict(d, "this plan measures E_y (90/270 deg), and the part's limit judges E (0/180 deg): sweep at 0 "
                              "deg, or a 0/180 pair");
            d.false_accept_probability.reset();
        }
    }
    d.detail_json = detail.dump();
    return d;
}

// Both axes: E_x from the 0/180 pair, E_y from 90/270; the part's quantity of the vector.
db::Determination two_axis(const Inputs& in, const Evidence& a, const Evidence& b) {
    const Evidence& x = a.orientation_deg % 180 == 0 ? a : b;
    const Evidence& y = a.orientation_deg % 180 == 0 ? b : a;
    const auto q = in.limit ? stored_quantity(in.limit->quantity) : db::Quantity::E;
    auto d = base(in, DeterminationKind::two_axis, q);
    d.sweep_ids = x.sweeps;
    d.sweep_ids.insert(d.sweep_ids.end(), y.sweeps.begin(), y.sweeps.end());
    std::sort(d.sweep_ids.begin(), d.sweep_ids.end());
    d.sweep_id = x.sweep_id;
    d.estimator = x.estimator;
    json detail = {{"evidence", json::array({evidence_json(x), evidence_json(y)})}};
    const auto why_x = unusable(x), why_y = unusable(y);
    if (!why_x.empty() || (!why_y.empty() && q != db::Quantity::E)) {
        d = no_verdict(d, !why_x.empty() ? "E_x: " + why_x : "E_y: " + why_y);
        d.detail_json = detail.dump();
        return d;
    }
    const double ex = *x.value_deg;
    detail["E_x_deg"] = ex;
    detail["E_x_u_deg"] = x.u_deg;
    if (why_y.empty()) {
        const double ey = *y.value_deg;
        const auto v = est::misalignment_vector(ex, x.u_deg, ey, y.u_deg);
        detail["E_y_deg"] = ey;
        detail["E_y_u_deg"] = y.u_deg;
        detail["magnitude_deg"] = v.magnitude_deg;
        detail["magnitude_u_deg"] = v.magnitude_u_deg;
        detail["direction_deg"] = v.direction_deg;
    } else {
        detail["E_y_not_judged"] = why_y;
    }
    const double k = std::max(x.k, y.k);
    if (q == db::Quantity::E) {
        judge(d, {ex, x.u_deg, x.expanded_u_deg, x.k, false}, in, detail);
    } else if (q == db::Quantity::magnitude) {
        const double ey = *y.value_deg;
        const auto v = est::misalignment_vector(ex, x.u_deg, ey, y.u_deg);
        // At |E| → 0 the linearised u vanishes into 0/0: take the larger component's u there.
        const double u = v.magnitude_deg > 1e-9 ? v.magnitude_u_deg : std::max(x.u_deg, y.u_deg);
        judge(d, {v.magnitude_deg, u, k * u, k, true}, in, detail);
    } else {
        // max_component: each component by the rule; fail if either fails, pass only if both pass.
        const double ey = *y.value_deg;
        const bool x_larger = std::fabs(ex) >= std::fabs(ey);
        const Evidence& big = x_larger ? x : y;
        judge(d, {x_larger ? ex : ey, big.u_deg, big.expanded_u_deg, big.k, false}, in, detail);
        if (in.limit && d.state != DeterminationState::review) {
            const double lim = in.limit->max_abs_misalignment_deg;
            const auto dx = decide(ex, x.u_deg, x.expanded_u_deg, lim, in.limit->verdict_rule);
            const auto dy = decide(ey, y.u_deg, y.expanded_u_deg, lim, in.limit->verdict_rule);
            detail["E_x_state"] = db::to_string(dx.state);
            detail["E_y_state"] = db::to_string(dy.state);
            if (dx.state == DeterminationState::fail || dy.state == DeterminationState::fail) {
                d.state = DeterminationState::fail;
                d.reason = dx.state == DeterminationState::fail ? "E_x is out of the limit" : "E_y is out of the limit";
                d.false_accept_probability.reset();
            } else if (dx.state == DeterminationState::pass && dy.state == DeterminationState::pass) {
                d.state = DeterminationState::pass;
                d.reason.clear();
                // Either component out: 1 − (1 − p_x)(1 − p_y), the components independent.
                const double px = probability_outside(ex, x.u_deg, lim), py = probability_outside(ey, y.u_deg, lim);
                d.false_accept_probability = 1 - (1 - px) * (1 - py);
            } else {
                d.state = DeterminationState::no_verdict;
                d.reason = (dx.state == DeterminationState::no_verdict ? "E_x: " + dx.reason : "E_y: " + dy.reason);
                d.false_accept_probability.reset();
            }
        }
    }
    d.detail_json = detail.dump();
    return d;
}

}  // namespace

db::Quantity stored_quantity(config::Quantity q) {
    switch (q) {
        case config::Quantity::E: return db::Quantity::E;
        case config::Quantity::magnitude: return db::Quantity::magnitude;
        case config::Quantity::max_component: return db::Quantity::max_component;
    }
    return db::Quantity::E;
}

double probability_outside(double v, double u, double limit, bool one_sided) {
    if (!(u > 0)) return std::fabs(v) > limit ? 1.0 : 0.0;
    const double above = 1.0 - normal_cdf((limit - v) / u);
    return one_sided ? above : normal_cdf((-limit - v) / u) + above;
}

Decision decide(double v, double u, double U, double limit, const std::string& rule, bool one_sided) {
    Decision d;
    const double a = std::fabs(v);
    if (rule == "guard_band") {
        if (a + U <= limit) d.state = DeterminationState::pass;
        else if (a - U > limit) d.state = DeterminationState::fail;
        else
            d.reason = strformat("|%s| = %.3f deg is within U = %.3f deg of the limit %.3f deg (guard band): the result "
                                 "cannot decide; measure with less uncertainty",
                                 one_sided ? "E" : "E", a, U, limit);
    } else {
        d.state = a <= limit ? DeterminationState::pass : DeterminationState::fail;
    }
    if (d.state == DeterminationState::pass) d.false_accept_probability = probability_outside(v, u, limit, one_sided);
    return d;
}

PairStanding pair_standing(const std::vector<est::Reversal>& devices) {
    PairStanding out;
    const std::size_t n = devices.size();
    out.z.assign(n, 0.0);
    out.suspect.assign(n, false);
    const auto z_of = [](const std::vector<est::Reversal>& ds, const est::PairOffset& p, std::size_t i) {
        const double var = ds[i].fixture_uncertainty_deg * ds[i].fixture_uncertainty_deg -
                           p.fixture_uncertainty_deg * p.fixture_uncertainty_deg;
        return var > 0 ? (ds[i].fixture_offset_deg - p.fixture_offset_deg) / std::sqrt(var) : 0.0;
    };
    if (n == 0) return out;
    const auto all = est::pair_fixture_offset(devices);
    for (std::size_t i = 0; i < n; ++i) out.z[i] = z_of(devices, all, i);
    if (all.consistent) return out;
    // Take out the worst, again, while the rest disagree: at most kMaxSuspectShare of the pair, and two must remain.
    std::vector<std::size_t> kept(n);
    for (std::size_t i = 0; i < n; ++i) kept[i] = i;
    const auto max_out = static_cast<std::size_t>(std::floor(kMaxSuspectShare * static_cast<double>(n) - 1e-9));
    std::vector<std::size_t> removed;
    for (;;) {
        std::vector<est::Reversal> rest;
        for (auto i : kept) rest.push_back(devices[i]);
        const auto p = est::pair_fixture_offset(rest);
        if (p.consistent) {
            out.rest = p;
            break;
        }
        if (removed.size() >= max_out || kept.size() <= 2) {
            out.rest_consistent = false;
            break;
        }
        std::size_t worst = 0;
        double worst_z = -1;
        for (std::size_t k = 0; k < kept.size(); ++k)
            if (const double z = std::fabs(z_of(rest, p, k)); z > worst_z) {
                worst_z = z;
                worst = k;
            }
        removed.push_back(kept[worst]);
        kept.erase(kept.begin() + static_cast<std::ptrdiff_t>(worst));
    }
    if (out.rest_consistent) {
        for (auto i : removed) out.suspect[i] = true;
    } else {
        // Nobody can be told apart: name the furthest (by the whole pair's z) as a hint, judge none.
        std::size_t worst = 0;
        for (std::size_t i = 1; i < n; ++i)
            if (std::fabs(out.z[i]) > std::fabs(out.z[worst])) worst = i;
        out.suspect[worst] = true;
        out.rest.reset();
    }
    return out;
}

db::Determination determine(const Inputs& in) {
    const bool paired = in.pair.has_value();
    const Evidence* here = paired ? &*in.pair : in.single ? &*in.single : nullptr;
    const auto part_q = in.limit ? stored_quantity(in.limit->quantity) : db::Quantity::E;
    const auto plan = in.limit ? in.limit->plan : config::Plan::single;
    if (!here) {
        db::Determination d = base(in, DeterminationKind::single, part_q);
        return no_verdict(d, "nothing to judge");  // the engine always gives one: a bug if seen
    }
    if (!in.waiting_deg.empty()) {
        auto sweeps = in.campaign_sweeps.empty() ? here->sweeps : in.campaign_sweeps;
        return pending(in, DeterminationKind::two_axis, part_q,
                       strformat("campaign %lld: waiting for %s deg", static_cast<long long>(in.campaign_id.value_or(0)),
                                 list_text(in.waiting_deg).c_str()),
                       std::move(sweeps), here->sweep_id);
    }
    if (!paired && plan != config::Plan::single) {
        const int partner = (here->orientation_deg + 180) % 360;
        return pending(in, DeterminationKind::reversal, part_q,
                       strformat("the part is judged by %s: waiting for this sweep's reversal partner at %d deg (start a run "
                                 "at %d deg with \"partner\": %lld)",
                                 plan == config::Plan::reversal ? "a reversal pair" : "a two-axis campaign", partner, partner,
                                 static_cast<long long>(in.run_id)),
                       here->sweeps, here->sweep_id);
    }
    if (paired && (plan == config::Plan::two_axis || in.other_pair)) {
        if (!in.other_pair)
            return pending(in, DeterminationKind::two_axis, part_q,
                           strformat("the part is judged on both axes: waiting for a %s reversal pair of the device",
                                     here->orientation_deg % 180 == 0 ? "90/270" : "0/180"),
                           here->sweeps, here->sweep_id);
        return two_axis(in, *here, *in.other_pair);
    }
    return one_axis(in, *here, !paired);
}

db::Determination reviewed(const db::Determination& d, bool accept, const std::string& note, const std::string& who) {
    auto out = d;
    out.id = 0;
    out.supersedes.reset();
    out.decided_utc.clear();
    auto detail = json::parse(d.detail_json, nullptr, false);
    if (!detail.is_object()) detail = json::object();
    detail["reviewed"] = {{"determination", d.id}, {"decision", accept ? "accept" : "reject"}, {"note", note}, {"by", who}};
    if (accept) {
        const auto& limit = d.limit_deg;
        if (d.value_deg && d.u_deg && limit) {
            const auto dec = decide(*d.value_deg, *d.u_deg, d.expanded_u_deg.value_or(0.0), *limit, d.rule,
                                    d.quantity == db::Quantity::magnitude);
            out.state = dec.state;
            out.reason = "accepted on review" + (note.empty() ? std::string() : ": " + note) +
                         (dec.reason.empty() ? "" : "; " + dec.reason);
            out.false_accept_probability = dec.false_accept_probability;
        } else {
            out.state = DeterminationState::no_verdict;
            out.reason = "accepted on review, but it has no value to judge";
        }
    } else {
        out.state = DeterminationState::no_verdict;
        out.false_accept_probability.reset();
        out.reason = "rejected on review" + (note.empty() ? std::string() : ": " + note) + ": measure the device again";
    }
    out.detail_json = detail.dump();
    return out;
}

db::Determination unanalysable(const Inputs& in, const std::string& why) {
    auto d = base(in, DeterminationKind::single, in.limit ? stored_quantity(in.limit->quantity) : db::Quantity::E);
    if (in.single) {
        d.sweep_ids = in.single->sweeps;
        d.sweep_id = in.single->sweep_id;
        d.estimator = in.single->estimator;
    }
    return no_verdict(std::move(d), strformat("sweep %lld could not be analysed (%s): check the device's output and its "
                                              "mounting, then measure it again",
                                              static_cast<long long>(d.sweep_id), why.c_str()));
}

db::Determination abandoned(const db::Determination& pending, const std::string& why) {
    auto out = pending;
    out.id = 0;
    out.supersedes.reset();
    out.decided_utc.clear();
    out.state = DeterminationState::no_verdict;
    out.false_accept_probability.reset();
    out.reason = why + ": its " + std::string(db::to_string(pending.kind)) + " plan is incomplete; start it again";
    auto detail = json::parse(pending.detail_json, nullptr, false);
    if (!detail.is_object()) detail = json::object();
    detail["abandoned"] = {{"determination", pending.id}, {"why", why}};
    out.detail_json = detail.dump();
    return out;
}

}  // namespace tiltbench::daemon::determination
