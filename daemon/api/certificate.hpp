// A device's calibration certificate (ISO/IEC 17025 7.8.2-7.8.4, 7.8.6, 7.8.8):
// its determination with the sweep that holds the judged estimate, as an HTML
// document that prints on A4, self-contained (its style and the fit figure
// inline, no script), so that a saved file or its PDF shows the same as the
// browser. Issued, it carries its number in <meta name="certificate-number">
// and on every printed page with "page x of y"; else it is a draft that says
// why, numbered by nothing.
#pragma once

#include <algorithm>
#include <optional>
#include <string>
#include <vector>

#include "http.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

struct CertificateInput {
    db::RunRow run;
    db::SweepRow sweep;
    std::vector<db::EstimateRow> estimates;  // the sweep's, reversal included
    std::optional<db::Verdict> verdict;        // the sweep's own (evidence), shown when it has no determination
    std::optional<db::Determination> determination;  // the device's judgement this sweep is evidence of
    struct Signed {
        db::SignatureRow row;
        bool valid = false;  // the determination still hashes as signed
    };
    std::vector<Signed> signatures;          // the determination's, oldest first
    std::optional<db::SweepRow> partner;     // the reversal partner, when the sweep has one
    std::optional<db::CertificateRow> certificate;  // as issued; none: a draft
    std::string draft_reason;                       // why it is a draft
    std::string fit_svg;                     // the fit figure ('' when it cannot be drawn)
    // The room during the sweep, from its points' environment readings (certificate_reply fills it).
    struct Readings {
        int n = 0;  // the points with a reading
        double min = 0, max = 0, sum = 0;
        void add(double v) {
            min = n ? std::min(min, v) : v;
            max = n ? std::max(max, v) : v;
            sum += v;
            ++n;
        }
        double mean() const { return n ? sum / n : 0.0; }
    };
    struct Room {
        int points = 0;                    // the sweep's
        Readings temperature_c, humidity_pct;
    };
    Room room;
    std::string made_utc;                    // when this rendering was made (a draft's date)
    std::string software_version, git_commit;  // of the service that made it
    std::string issued_by;                     // which service: "station bench-a", "the lab's central service (...)"
};

// The expanded uncertainty U = k u of an estimate with how k was chosen (GUM):
// the result's budget when it has one (k from the effective degrees of
// freedom, Welch–Satterthwaite), else Student's t(0.975) on the fit's residual
// degrees of freedom, else k = 2 (a normal distribution: the derivative
// methods' bootstrap u has no degrees of freedom to speak of).
struct Expanded {
    double k = 2.0, expanded_u_deg = 0.0;
    std::string basis;
};
std::optional<Expanded> expanded_uncertainty(const db::EstimateRow& e);

std::string certificate_html(const CertificateInput& in);

// GET /devices/{serial}/certificate[?sweep=ID]: the sweep asked for (0 when
// none: the device's latest completed one), or the 400 for a bad ?sweep.
std::optional<http::Response> asked_sweep(const http::Request& rq, std::int64_t& sweep_id);
// The certificate served: `in` with its fit figure drawn from `points`
// (by the run's config), issued now, as HTML with kCertificatePolicy.
// in.software_version is the caller's; the git commit this build's.
http::Response certificate_reply(CertificateInput in, const std::vector<db::PointRow>& points);

// What a certificate is served with: its own inline style, no script at all.
inline constexpr const char* kCertificatePolicy = "default-src 'none'; style-src 'unsafe-inline'; img-src data:";

}  // namespace tiltbench::daemon
