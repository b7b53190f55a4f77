// The SVG of a Figure: a plot area with a frame, 1-2-5 ticks and a grid,
// the series, the markers, the title and a legend. Numbers are written with
// one decimal of a pixel: a 2001-point sweep stays well under 200 KB.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string_view>

#include "tiltbench/plots/plot.hpp"

namespace tiltbench::plot {

namespace {

// Ticks at 1, 2 or 5 × 10^k, about `target` of them over [lo, hi].
std::vector<double> nice_ticks(double lo, double hi, int target) {
    const double span = hi - lo;
    if (!(span > 0) || !std::isfinite(span)) return {lo};
    const double raw = span / target, mag = std::pow(10.0, std::floor(std::log10(raw)));
    const double r = raw / mag;
    const double step = (r < 1.5 ? 1 : r < 3.5 ? 2 : r < 7.5 ? 5 : 10) * mag;
    std::vector<double> t;
    for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step)
        t.push_back(std::fabs(v) < step * 1e-9 ? 0.0 : v);
    return t;
}

std::string tick_text(double v, double step) {
    const int decimals = step >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
    char b[32];
    std::snprintf(b, sizeof b, "%.*f", std::min(decimals, 6), v);
    // A value that rounds to zero is "0", never "-0" (or "-0.00").
    if (b[0] == '-' && std::string_view(b + 1).find_first_not_of("0.") == std::string_view::npos) return b + 1;
    return b;
}

struct Range {
    double lo = std::numeric_limits<double>::infinity(), hi = -std::numeric_limits<double>::infinity();
    void add(double v) {
        if (!std::isfinite(v)) return;
        lo = std::min(lo, v);
        hi = std::max(hi, v);
    }
    void settle() {
        if (!(lo <= hi)) lo = 0, hi = 1;
        if (hi - lo < 1e-12 * std::max(1.0, std::fabs(hi))) {
            const double pad = std::max(std::fabs(hi) * 0.05, 1e-9);
            lo -= pad;
            hi += pad;
        }
    }
};

}  // namespace

namespace {

// v with one decimal, as "%.1f" writes it for pixel coordinates (|v| < 1e15),
// without printf's arbitrary-precision path: most of a big figure's time.
void put1(std::string& o, double v) {
    long long t = std::llround(v * 10.0);
    if (t < 0) {
        o += '-';
        t = -t;
    }
    char buf[24];
    auto r = std::to_chars(buf, buf + sizeof buf, t / 10);
    *r.ptr++ = '.';
    *r.ptr++ = static_cast<char>('0' + t % 10);
    o.append(buf, r.ptr);
}

// Above this many points a series is drawn as one path of dots, not circles.
constexpr std::size_t kDotPathPoints = 500;

}  // namespace

std::string xml_escape(std::string_view s) {
    std::string out;
    out.reserve(s.size());
    for (char c : s) {
        switch (c) {
            case '&': out += "&amp;"; break;
            case '<': out += "&lt;"; break;
            case '>': out += "&gt;"; break;
            case '"': out += "&quot;"; break;
            default: out += c;
        }
    }
    return out;
}

namespace {

// The figure's frame: its size, the plot area in pixels, the data's ranges
// (so where a value is drawn), and the SVG text being written.
struct Canvas {
    const Figure& f;
    double W, H, left = 92, right = 24, top, bottom = 64, pw, ph;
    Range xr, yr;
    std::string o;
    explicit Canvas(const Figure& fig)
        : f(fig), W(fig.width_px), H(fig.height_px), top(fig.subtitle.empty() ? 48 : 72), pw(W - left - right),
          ph(H - top - bottom) {}
    double X(double x) const { return left + (x - xr.lo) / (xr.hi - xr.lo) * pw; }
    double Y(double y) const { return top + (yr.hi - y) / (yr.hi - yr.lo) * ph; }
    template <class... Args>
    void add(const char* fmt, Args... args) {
        char b[256];
        std::snprintf(b, sizeof b, fmt, args...);
        o += b;
    }
};

// The ranges every series, marker, line and category needs room in; y padded by 5 %.
void fit_ranges(Canvas& c) {
    const Figure& f = c.f;
    Range& xr = c.xr;
    Range& yr = c.yr;
    for (const auto& s : f.series)
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            xr.add(s.x[i]);
            const double e = i < s.y_err.size() && std::isfinite(s.y_err[i]) ? s.y_err[i] : 0.0;
            yr.add(s.y[i] - e);
            yr.add(s.y[i] + e);
            if (s.bar_width > 0) {  // a bar stands on 0 and is as wide as it says
                yr.add(0.0);
                xr.add(s.x[i] - s.bar_width / 2);
                xr.add(s.x[i] + s.bar_width / 2);
            }
        }
    for (const auto& m : f.markers) xr.add(m.x);
    for (const auto& h : f.hlines) yr.add(h.y);
    for (const auto& c : f.x_categories) {  // half a step of room either side of the first and last
        xr.add(c.first - 0.5);
        xr.add(c.first + 0.5);
    }
    if (f.y_zero_line) yr.add(*f.y_zero_line);
    if (f.x_from) xr.add(*f.x_from);
    if (f.x_to) xr.add(*f.x_to);
    xr.settle();
    if (f.y_min) yr.lo = std::max(yr.lo, *f.y_min);
    if (f.y_max) yr.hi = std::min(yr.hi, *f.y_max);
    yr.settle();
    const double ypad = 0.05 * (yr.hi - yr.lo);
    yr.lo -= ypad;
    yr.hi += ypad;
}

void draw_title(Canvas& c) {
    const Figure& f = c.f;
    auto& o = c.o;
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    const double W = c.W;
    add("<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 %d %d\" width=\"%d\" height=\"%d\" "
        "font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" role=\"img\">\n",
        f.width_px, f.height_px, f.width_px, f.height_px);
    o += "<title>" + xml_escape(f.title) + "</title>\n";
    add("<rect width=\"%d\" height=\"%d\" fill=\"#ffffff\"/>\n", f.width_px, f.height_px);
    // A long title gets a smaller font, never less than 11 px: a DejaVu Sans glyph is about 0.6 em wide.
    const auto fitted_size = [&](const std::string& text, double size) {
        return std::max(11.0, std::min(size, (W - 24) / (0.6 * std::max<std::size_t>(1, text.size()))));
    };
    add("<text x=\"%.1f\" y=\"28\" text-anchor=\"middle\" font-size=\"%.1f\" font-weight=\"bold\">", W / 2, fitted_size(f.title, 20));
    o += xml_escape(f.title) + "</text>\n";
    if (!f.subtitle.empty()) {
        add("<text x=\"%.1f\" y=\"54\" text-anchor=\"middle\" font-size=\"%.1f\">", W / 2, fitted_size(f.subtitle, 16));
        o += xml_escape(f.subtitle) + "</text>\n";
    }
}

void draw_axes(Canvas& c) {
    const Figure& f = c.f;
    auto& o = c.o;
    const double left = c.left, top = c.top, pw = c.pw, ph = c.ph;
    const auto X = [&](double x) { return c.X(x); };
    const auto Y = [&](double y) { return c.Y(y); };
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    const double H = c.H;
    const Range& xr = c.xr;
    const Range& yr = c.yr;
    // Grid and ticks.
    const auto xt = nice_ticks(xr.lo, xr.hi, 8);
    auto yt = nice_ticks(yr.lo, yr.hi, 6);
    if (f.y_counts && yt.size() > 1 && yt[1] - yt[0] < 1) {  // no 0.2 of a device
        yt.clear();
        for (double v = std::ceil(yr.lo); v <= yr.hi; v += 1) yt.push_back(v);
    }
    const double xstep = xt.size() > 1 ? xt[1] - xt[0] : 1, ystep = yt.size() > 1 ? yt[1] - yt[0] : 1;
    o += "<g stroke=\"#e3e3e3\" stroke-width=\"1\">\n";
    if (f.x_categories.empty())
        for (double v : xt) add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>\n", X(v), top, X(v), top + ph);
    for (double v : yt) add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>\n", left, Y(v), left + pw, Y(v));
    o += "</g>\n<g font-size=\"14\" fill=\"#222\">\n";
    if (f.x_categories.empty()) {
        for (double v : xt)
            add("<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>\n", X(v), top + ph + 20, tick_text(v, xstep).c_str());
    } else {
        // Every k-th category labelled so that labels do not overlap (a 14 px glyph is ~8.4 px wide), slanted when long.
        std::size_t longest = 1;
        for (const auto& c : f.x_categories) longest = std::max(longest, c.second.size());
        const double slot_px = pw / static_cast<double>(f.x_categories.size());
        const bool slant = 8.4 * static_cast<double>(longest) > slot_px;
        const double needed_px = slant ? 18.0 : 8.4 * static_cast<double>(longest) + 8;
        const std::size_t every = std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(needed_px / slot_px)));
        for (std::size_t i = 0; i < f.x_categories.size(); i += every) {
            const auto& [x, label] = f.x_categories[i];
            if (slant)
                add("<text transform=\"translate(%.1f %.1f) rotate(-25)\" text-anchor=\"end\" font-size=\"12\">", X(x) + 4,
                    top + ph + 16);
            else
                add("<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">", X(x), top + ph + 20);
            o += xml_escape(label) + "</text>\n";
        }
    }
    for (double v : yt)
        add("<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\" dominant-baseline=\"middle\">%s</text>\n", left - 8, Y(v),
            tick_text(v, ystep).c_str());
    o += "</g>\n";
    add("<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\" font-size=\"16\">", left + pw / 2, H - 16);
    o += xml_escape(f.x_label) + "</text>\n";
    add("<text transform=\"translate(22 %.1f) rotate(-90)\" text-anchor=\"middle\" font-size=\"16\">", top + ph / 2);
    o += xml_escape(f.y_label) + "</text>\n";
}

void draw_reference_lines(Canvas& c) {
    const Figure& f = c.f;
    auto& o = c.o;
    const double left = c.left, top = c.top, pw = c.pw, ph = c.ph;
    const auto Y = [&](double y) { return c.Y(y); };
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    // The data, clipped to the plot area.
    add("<clipPath id=\"area\"><rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/></clipPath>\n", left, top, pw, ph);
    o += "<g clip-path=\"url(#area)\">\n";
    if (f.y_zero_line)
        add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#888\" stroke-width=\"1\"/>\n", left, Y(*f.y_zero_line),
            left + pw, Y(*f.y_zero_line));
    for (const auto& h : f.hlines) {
        add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" stroke-width=\"1.5\"%s/>\n", left, Y(h.y),
            left + pw, Y(h.y), h.color.c_str(), h.dashed ? " stroke-dasharray=\"6 4\"" : "");
        if (!h.label.empty()) {
            add("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" fill=\"%s\" text-anchor=\"end\">", left + pw - 6, Y(h.y) - 5,
                h.color.c_str());
            o += xml_escape(h.label) + "</text>\n";
        }
    }
}

// One series: bars, a line (broken at each NaN), or points with their error bars and labels.
void draw_series(Canvas& c, const Series& s) {
    auto& o = c.o;
    const auto X = [&](double x) { return c.X(x); };
    const auto Y = [&](double y) { return c.Y(y); };
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    if (s.bar_width > 0) {
        o += "<g class=\"bars\" fill=\"" + s.color + "\" stroke=\"#ffffff\" stroke-width=\"1\">\n";
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) || s.y[i] == 0) continue;
            const double x0 = X(s.x[i] - s.bar_width / 2), x1 = X(s.x[i] + s.bar_width / 2);
            const double y0 = Y(std::max(0.0, s.y[i])), y1 = Y(std::min(0.0, s.y[i]));
            add("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/>\n", x0, y0, x1 - x0, y1 - y0);
        }
        o += "</g>\n";
        return;
    }
    if (s.line) {  // a polyline per run of finite points: a NaN breaks the line (a pole)
        bool open = false;
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            const bool finite = std::isfinite(s.x[i]) && std::isfinite(s.y[i]);
            if (!finite) {
                if (open) o += "\"/>\n";
                open = false;
                continue;
            }
            if (!open) o += "<polyline fill=\"none\" stroke=\"" + s.color + "\" stroke-width=\"2\" points=\"";
            if (open) o += ' ';
            put1(o, X(s.x[i]));
            o += ',';
            put1(o, Y(s.y[i]));
            open = true;
        }
        if (open) o += "\"/>\n";
        return;
    }
    // The error bars as one path (M x,y0 V y1 each: a 2001-point sweep stays small), then the points.
    std::string bars;
    for (std::size_t i = 0; i < s.x.size() && i < s.y_err.size(); ++i) {
        if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) || !std::isfinite(s.y_err[i]) || !(s.y_err[i] > 0)) continue;
        const double y0 = Y(s.y[i] - s.y_err[i]), y1 = Y(s.y[i] + s.y_err[i]);
        if (y0 - y1 <= 2.0) continue;  // shorter than the mark: not drawn
        bars += 'M';
        put1(bars, X(s.x[i]));
        bars += ',';
        put1(bars, y0);
        bars += 'V';
        put1(bars, y1);
    }
    if (!bars.empty()) o += "<path class=\"bars\" fill=\"none\" stroke=\"" + s.color + "\" stroke-width=\"1\" d=\"" + bars + "\"/>\n";
    if (s.x.size() > kDotPathPoints && s.point_labels.empty()) {
        // Many points: one path of zero-length round-capped strokes (a dot each), a third of the bytes of circles.
        o += "<path class=\"points\" fill=\"none\" stroke=\"" + s.color +
             "\" stroke-width=\"5.2\" stroke-linecap=\"round\" d=\"";
        for (std::size_t i = 0; i < s.x.size(); ++i)
            if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
                o += 'M';
                put1(o, X(s.x[i]));
                o += ' ';
                put1(o, Y(s.y[i]));
                o += "h0";
            }
        o += "\"/>\n";
    } else {
        o += "<g class=\"points\" fill=\"" + s.color + "\">\n";
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
            o += "<circle cx=\"";
            put1(o, X(s.x[i]));
            o += "\" cy=\"";
            put1(o, Y(s.y[i]));
            o += s.point_labels.empty() ? "\" r=\"2.6\"/>\n" : "\" r=\"4.0\"/>\n";
        }
        o += "</g>\n";
    }
    if (!s.point_labels.empty()) {
        o += "<g font-size=\"12\" fill=\"" + s.color + "\" text-anchor=\"middle\">\n";
        for (std::size_t i = 0; i < s.x.size() && i < s.point_labels.size(); ++i) {
            if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) || s.point_labels[i].empty()) continue;
            const double e = i < s.y_err.size() && std::isfinite(s.y_err[i]) ? s.y_err[i] : 0.0;
            add("<text x=\"%.1f\" y=\"%.1f\">", X(s.x[i]), Y(s.y[i] + e) - 7);
            o += xml_escape(s.point_labels[i]) + "</text>\n";
        }
        o += "</g>\n";
    }
}

// The vertical markers with their labels, each label moved down past one it would overlap; where they went.
std::vector<std::pair<double, double>> draw_markers(Canvas& c) {
    const Figure& f = c.f;
    auto& o = c.o;
    const double left = c.left, top = c.top, pw = c.pw, ph = c.ph;
    const auto X = [&](double x) { return c.X(x); };
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    std::vector<std::pair<double, double>> placed;  // labels drawn: (x, y); a label near one goes below it
    for (const auto& m : f.markers) {
        double label_y = top + 16;
        for (bool moved = true; moved;) {
            moved = false;
            for (const auto& [px, py] : placed)
                if (std::fabs(px - X(m.x)) < 7.8 * static_cast<double>(m.label.size() + 2) && std::fabs(py - label_y) < 1) {
                    label_y += 16;
                    moved = true;
                }
        }
        placed.emplace_back(X(m.x), label_y);
        add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" stroke-width=\"1.5\"%s/>\n", X(m.x), top, X(m.x),
            top + ph, m.color.c_str(), m.dashed ? " stroke-dasharray=\"6 4\"" : "");
        add("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" fill=\"%s\" text-anchor=\"%s\">", X(m.x) + (X(m.x) > left + pw / 2 ? -4 : 4),
            label_y, m.color.c_str(), X(m.x) > left + pw / 2 ? "end" : "start");
        o += xml_escape(m.label) + "</text>\n";
    }
    return placed;
}

// Legend, inside the frame on a white card, in the corner where it hides the fewest points and no marker label.
void draw_legend(Canvas& c, const std::vector<std::pair<double, double>>& placed) {
    const Figure& f = c.f;
    auto& o = c.o;
    const double left = c.left, top = c.top, pw = c.pw, ph = c.ph;
    const auto X = [&](double x) { return c.X(x); };
    const auto Y = [&](double y) { return c.Y(y); };
    const auto add = [&](const char* fmt, auto... args) { c.add(fmt, args...); };
    double ly = top + 36;
    int labelled = 0;
    std::size_t longest = 0;
    for (const auto& s : f.series) {
        labelled += !s.label.empty();
        longest = std::max(longest, s.label.size());
    }
    const double card_w = 44 + 0.6 * 14 * static_cast<double>(longest), card_h = 22.0 * labelled + 6;
    // The corner whose card would hide the fewest points.
    double lx = left + pw - card_w - 4;
    {
        const double xs[2] = {left + 12, left + pw - card_w - 4}, ys[2] = {top + 36, top + ph - card_h - 4};
        std::size_t best = std::numeric_limits<std::size_t>::max();
        for (double cy : ys)
            for (double cx : xs) {
                std::size_t hidden = 0;
                const double x0 = cx - 8, x1 = cx - 8 + card_w, y0 = cy - 14, y1 = cy - 14 + card_h;
                for (const auto& s : f.series)
                    for (std::size_t i = 0; i < s.x.size(); ++i) {
                        if (s.bar_width > 0) {  // a bar: the pixels of it the card would cover (a point's worth per 50)
                            const double bx0 = X(s.x[i] - s.bar_width / 2), bx1 = X(s.x[i] + s.bar_width / 2);
                            const double by0 = Y(std::max(0.0, s.y[i])), by1 = Y(std::min(0.0, s.y[i]));
                            const double w = std::min(x1, bx1) - std::max(x0, bx0), h = std::min(y1, by1) - std::max(y0, by0);
                            if (w > 0 && h > 0) hidden += 1 + static_cast<std::size_t>(w * h / 50);
                            continue;
                        }
                        const double px = X(s.x[i]), py = Y(s.y[i]);
                        hidden += px >= x0 && px <= x1 && py >= y0 && py <= y1;
                    }
                for (const auto& [px, py] : placed)  // a marker's label must not go under the card at all
                    hidden += 100000 * (px >= cx - 8 - 120 && px <= cx - 8 + card_w + 120 && py >= cy - 14 && py <= cy - 14 + card_h);
                if (hidden < best) {
                    best = hidden;
                    lx = cx;
                    ly = cy;
                }
            }
    }
    if (labelled)
        add("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%d\" fill=\"#ffffff\" fill-opacity=\"0.9\" stroke=\"#bbb\"/>\n",
            lx - 8, ly - 14, card_w, 22 * labelled + 6);
    for (const auto& s : f.series) {
        if (s.label.empty()) continue;
        if (s.bar_width > 0)
            add("<rect x=\"%.1f\" y=\"%.1f\" width=\"16\" height=\"12\" fill=\"%s\"/>", lx + 4, ly - 6, s.color.c_str());
        else if (s.line)
            add("<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" stroke-width=\"2\"/>", lx, ly, lx + 24, ly,
                s.color.c_str());
        else
            add("<circle cx=\"%.1f\" cy=\"%.1f\" r=\"3.5\" fill=\"%s\"/>", lx + 12, ly, s.color.c_str());
        add("<text x=\"%.1f\" y=\"%.1f\" font-size=\"14\" dominant-baseline=\"middle\">", lx + 32, ly);
        o += xml_escape(s.label) + "</text>\n";
        ly += 22;
    }
}

}  // namespace

std::string render_svg(const Figure& f) {
    Canvas c(f);
    fit_ranges(c);
    std::size_t points = 0;
    for (const auto& s : f.series) points += s.x.size();
    c.o.reserve(4096 + 64 * points);
    draw_title(c);
    draw_axes(c);
    draw_reference_lines(c);
    for (const auto& s : f.series) draw_series(c, s);
    c.o += "</g>\n";
    const auto placed = draw_markers(c);
    c.add("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" stroke=\"#222\" stroke-width=\"1\"/>\n", c.left, c.top,
        c.pw, c.ph);
    draw_legend(c, placed);
    c.o += "</svg>\n";
    return c.o;
}

}  // namespace tiltbench::plot
