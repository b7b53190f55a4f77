// sim: the simulated fixture, inclinometer and accelerometer (up to 8 DUTs).
#include "tiltbench/drivers/sim.hpp"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <limits>
#include <optional>
#include <random>

#include "../core/factories.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/core/json_reader.hpp"
#include "tiltbench/estimators/model.hpp"

namespace tiltbench::drv {

// ---- the world --------------------------------------------------------

void SimWorld::set_motion(const SimMotion& m) {
    std::lock_guard<std::mutex> lock(mu_);
    m_ = m;
}
SimMotion SimWorld::motion() const {
    std::lock_guard<std::mutex> lock(mu_);
    return m_;
}

double SimWorld::angle_locked(double t) const {
    double knock = 0.0;
    if (knock_start_s_ && m_.knock && t >= *knock_start_s_ && t < *knock_start_s_ + m_.knock->duration_s)
        knock = m_.knock->deg * std::sin(2.0 * est::kPi * m_.knock->hz * (t - *knock_start_s_));
    if (t <= t0_) return from_ + knock;
    if (t < arrive_) return from_ + (to_ - from_) * (t - t0_) / (arrive_ - t0_) + knock;
    const double dt = t - arrive_;
    return to_ + ring_ * std::exp(-dt / m_.settle_time_constant_s) * std::cos(2.0 * est::kPi * m_.ringing_hz * dt) + knock;
}

void SimWorld::sampled_at(double angle_deg, double t_s) {
    std::lock_guard<std::mutex> lock(mu_);
    if (m_.knock && !knock_start_s_ && std::fabs(angle_deg - m_.knock->at_deg) < 0.5) knock_start_s_ = t_s;
}

double SimWorld::angle_at(double t_s) const {
    std::lock_guard<std::mutex> lock(mu_);
    return angle_locked(t_s);
}

void SimWorld::move_to(double target_deg) {
    std::lock_guard<std::mutex> lock(mu_);
    const double now = clock_.now_s();
    from_ = angle_locked(now);
    to_ = target_deg;
    jammed_ = false;
    if (m_.jam_at_deg) {  // a move that reaches or crosses the jam stops there; from it, only back the way it came
        const double a = from_ - *m_.jam_at_deg, b = to_ - *m_.jam_at_deg;
        if (std::fabs(a) > 1e-9) {
            jammed_ = a * b <= 0;
            jam_side_ = a > 0 ? 1 : -1;
        } else {
            jammed_ = b * jam_side_ <= 0;
        }
        if (jammed_) to_ = *m_.jam_at_deg;
    }
    t0_ = now;
    const double distance = std::fabs(to_ - from_);
    arrive_ = now + distance / m_.slew_deg_per_s;
    // A short move rings less: the ring scales with the distance up to 1°.
    ring_ = m_.ringing_deg * std::min(1.0, distance);
}

void SimWorld::stop() {
    std::lock_guard<std::mutex> lock(mu_);
    const double now = clock_.now_s();
    from_ = to_ = angle_locked(now);
    t0_ = arrive_ = now;
    ring_ = 0.0;
    jammed_ = false;
}

void SimWorld::place(double angle_deg) {
    std::lock_guard<std::mutex> lock(mu_);
    from_ = to_ = angle_deg;
    t0_ = arrive_ = clock_.now_s();
    ring_ = 0.0;
    jammed_ = false;
}

double SimWorld::target_deg() const {
    std::lock_guard<std::mutex> lock(mu_);
    return to_;
}

double SimWorld::arrives_at_s() const {
    std::lock_guard<std::mutex> lock(mu_);
    return arrive_;
}

double SimWorld::in_position_at_s() const {
    std::lock_guard<std::mutex> lock(mu_);
    if (jammed_) return std::numeric_limits<double>::infinity();
    if (ring_ <= m_.in_position_deg) return arrive_;
    return arrive_ + m_.settle_time_constant_s * std::log(ring_ / m_.in_position_deg);
}

bool SimWorld::moving() const { return clock_.now_s() < in_position_at_s(); }

std::shared_ptr<SimWorld> sim_world(BuildContext& ctx) {
    auto& slot = ctx.shared["sim.world"];
    if (!slot) slot = std::make_shared<SimWorld>(ctx.clock);
    return std::static_pointer_cast<SimWorld>(slot);
}

namespace {

DeviceInfo sim_info(const char* model) { return {"sim", "tiltbench", model, "1", "SIM-0001", "in-process"}; }

// ---- fixture ------------------------------------------------------------

class SimFixture final : public Fixture {
public:
    SimFixture(std::shared_ptr<SimWorld> w) : w_(std::move(w)) {}
    void open(const Io&) override { open_ = true; }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    DeviceInfo describe() const override { return sim_info("sim tilt stage"); }
    void move_to(double angle_deg, const Io& io) override {
        require_open();
        io.check(name(), "move");
        const auto m = w_->motion();
        if (angle_deg < m.min_deg || angle_deg > m.max_deg) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "move to %+.3f deg is outside the travel %+.1f..%+.1f deg", angle_deg,
                          m.min_deg, m.max_deg);
            throw DriverError(ErrorKind::device_exception, name(), buf);
        }
        w_->move_to(angle_deg);
    }
    void wait_in_position(const Io& io) override {
        require_open();
        const double at = w_->in_position_at_s();
        if (at > io.deadline_s) {
            io.clock.sleep_until_s(io.deadline_s, io.cancel);
            io.check(name(), "wait in position");
            throw DriverError(ErrorKind::timeout, name(), "not in position before the deadline");
        }
        if (!io.clock.sleep_until_s(at, io.cancel)) io.check(name(), "wait in position");
    }
    void stop(const Io&) override { w_->stop(); }
    std::optional<double> speed_deg_per_s() const override { return w_->motion().slew_deg_per_s; }
    FixtureStatus status(const Io&) override {
        FixtureStatus s;
        s.moving = w_->moving();
        s.in_position = !s.moving;
        s.position_deg = w_->angle_deg();
        return s;
    }

private:
    void require_open() const {
        if (!open_) throw DriverError(ErrorKind::disconnected, name(), "not open");
    }
    std::shared_ptr<SimWorld> w_;
    bool open_ = false;
};

// ---- inclinometer --------------------------------------------------------

struct SimInclinometerConfig {
    double resolution_deg = 0.1, zero_offset_deg = 0.0, noise_deg = 0.0, lag_s = 0.0;
    double scale_error = 0.0;  // reads θ(1 + scale_error): a miscalibrated inclinometer
    double temperature_c = 25.0, sample_period_s = 0.02;
    unsigned long long seed = 1;
};

class SimInclinometer final : public Inclinometer {
public:
    SimInclinometer(std::shared_ptr<SimWorld> w, SimInclinometerConfig c) : w_(std::move(w)), c_(c), rng_(c.seed) {}
    void open(const Io&) override { open_ = true; }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    DeviceInfo describe() const override { return sim_info("sim inclinometer"); }
    TiltSample read(const Io& io) override {
        if (!open_) throw DriverError(ErrorKind::disconnected, name(), "not open");
        // One reading per sample period: wait for the next one.
        const double next = io.next_sample(last_, c_.sample_period_s, name());
        std::normal_distribution<double> z(0.0, 1.0);
        double a = w_->angle_at(next - c_.lag_s) * (1.0 + c_.scale_error) + c_.zero_offset_deg + c_.noise_deg * z(rng_);
        if (c_.resolution_deg > 0.0) a = std::round(a / c_.resolution_deg) * c_.resolution_deg;
        return {a, c_.temperature_c, next};
    }

private:
    std::shared_ptr<SimWorld> w_;
    SimInclinometerConfig c_;
    std::mt19937_64 rng_;
    double last_ = -1e300;
    bool open_ = false;
};

// ---- environment -----------------------------------------------------------

// The room: a temperature that drifts linearly from temperature_c, a
// humidity, each with its noise, rounded to the resolution a sensor reports.
struct SimEnvironmentConfig {
    double temperature_c = 22.0, drift_c_per_h = 0.0, noise_c = 0.02;
    double humidity_pct = 45.0, humidity_noise_pct = 0.2;
    double resolution = 0.1;  // both, like the XY-MD02's 0.1 degC and 0.1 %RH
    unsigned long long seed = 3;
};

class SimEnvironment final : public EnvironmentSensor {
public:
    SimEnvironment(std::shared_ptr<SimWorld> w, SimEnvironmentConfig c) : w_(std::move(w)), c_(c), rng_(c.seed) {}
    void open(const Io&) override { open_ = true; }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    DeviceInfo describe() const override { return sim_info("sim environment"); }
    EnvironmentSample read(const Io& io) override {
        if (!open_) throw DriverError(ErrorKind::disconnected, name(), "not open");
        std::normal_distribution<double> z(0.0, 1.0);
        const double t_s = io.clock.now_s();
        const auto rounded = [&](double v) { return c_.resolution > 0 ? std::round(v / c_.resolution) * c_.resolution : v; };
        EnvironmentSample s;
        s.temperature_c = rounded(c_.temperature_c + c_.drift_c_per_h * t_s / 3600.0 + c_.noise_c * z(rng_));
        s.humidity_pct = rounded(std::clamp(c_.humidity_pct + c_.humidity_noise_pct * z(rng_), 0.0, 100.0));
        s.time_s = t_s;
        return s;
    }

private:
    std::shared_ptr<SimWorld> w_;  // its clock's room
    SimEnvironmentConfig c_;
    std::mt19937_64 rng_;
    bool open_ = false;
};

// ---- accelerometer ---------------------------------------------------------

struct SimDut {
    std::string name;
    est::SensorModel model;  // misalignment_deg is E_x
    double misalignment_y_deg = 0.0;  // E_y
    double noise_v = 0.002;
    double drift_v_per_s = 0.0;
    std::optional<double> stuck_v;  // a dead device: its output stuck at this voltage, whatever the tilt
    // A glitch: the first `samples` samples read within 0.5 deg of at_deg carry v more (a knock, a contact bounce).
    struct Glitch {
        double at_deg = 0, v = 0;
        int samples = 0;
    };
    std::optional<Glitch> glitch;
};

class SimAccelerometer final : public Accelerometer {
public:
    SimAccelerometer(std::shared_ptr<SimWorld> w, std::vector<SimDut> duts, double period_s, unsigned long long seed)
        : w_(std::move(w)), duts_(std::move(duts)), period_(period_s), rng_(seed), t_open_(w_->clock().now_s()) {}
    void open(const Io&) override { open_ = true; }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    DeviceInfo describe() const override { return sim_info("sim DUT board"); }
    void mounted_at(int orientation_deg) override { orientation_deg_ = orientation_deg; }
    std::size_t channel_count() const override { return duts_.size(); }
    std::vector<std::string> channel_names() const override {
        std::vector<std::string> n;
        for (const auto& d : duts_) n.push_back(d.name);
        return n;
    }
    AccelSample read(const Io& io) override {
        if (!open_) throw DriverError(ErrorKind::disconnected, name(), "not open");
        const double next = io.next_sample(last_, period_, name());
        w_->sampled_at(w_->angle_at(next), next);
        const double angle = w_->angle_at(next);
        std::normal_distribution<double> z(0.0, 1.0);
        AccelSample s;
        s.time_s = next;
        for (auto& d : duts_) {
            est::SensorModel m = d.model;  // the component this mounting exposes
            m.misalignment_deg = est::exposed_misalignment_deg(d.model.misalignment_deg, d.misalignment_y_deg, orientation_deg_);
            double glitch_v = 0;
            if (d.glitch && d.glitch->samples > 0 && std::fabs(angle - d.glitch->at_deg) < 0.5) {
                glitch_v = d.glitch->v;
                --d.glitch->samples;
            }
            s.volts.push_back(d.stuck_v ? *d.stuck_v
                                        : est::model_output_v(m, angle) + d.drift_v_per_s * (next - t_open_) + d.noise_v * z(rng_) +
                                              glitch_v);
        }
        return s;
    }

private:
    std::shared_ptr<SimWorld> w_;
    std::vector<SimDut> duts_;
    double period_;
    std::mt19937_64 rng_;
    double t_open_;
    double last_ = -1e300;
    bool open_ = false;
    int orientation_deg_ = 0;
};

constexpr std::size_t kMaxDuts = 8;

}  // namespace

std::unique_ptr<Device> make_sim_fixture(const nlohmann::json& j, const std::string& path, BuildContext& ctx,
                                         std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    SimMotion m;
    m.slew_deg_per_s = r.number_in("slew_deg_per_s", false, m.slew_deg_per_s, 0.01, 1000.0);
    m.ringing_deg = r.number_in("ringing_deg", false, m.ringing_deg, 0.0, 10.0);
    m.ringing_hz = r.number_in("ringing_hz", false, m.ringing_hz, 0.01, 1000.0);
    m.settle_time_constant_s = r.number_in("settle_time_constant_s", false, m.settle_time_constant_s, 1e-4, 60.0);
    m.in_position_deg = r.number_in("in_position_deg", false, m.in_position_deg, 1e-6, 10.0);
    m.min_deg = r.number_in("min_deg", false, m.min_deg, -360.0, 360.0);
    m.max_deg = r.number_in("max_deg", false, m.max_deg, -360.0, 360.0);
    const double start = r.number_in("start_deg", false, 0.0, -360.0, 360.0);
    if (j.is_object() && j.contains("jam_at_deg")) m.jam_at_deg = r.number_in("jam_at_deg", true, 0.0, -360.0, 360.0);
    if (const nlohmann::json* k = r.object("knock", false)) {
        json::ObjectReader kr(*k, r.path("knock"), errors);
        SimKnock kn;
        kn.at_deg = kr.number_in("at_deg", true, 0.0, -360.0, 360.0);
        kn.deg = kr.number_in("deg", false, kn.deg, 0.0, 90.0);
        kn.hz = kr.number_in("hz", false, kn.hz, 0.01, 1000.0);
        kn.duration_s = kr.number_in("duration_s", false, kn.duration_s, 0.0, 60.0);
        kr.reject_unknown();
        m.knock = kn;
    }
    r.reject_unknown();
    if (m.max_deg <= m.min_deg) r.error(r.path("max_deg"), "must be above min_deg");
    auto w = sim_world(ctx);
    w->set_motion(m);
    w->place(start);
    return std::make_unique<SimFixture>(w);
}

std::unique_ptr<Device> make_sim_inclinometer(const nlohmann::json& j, const std::string& path, BuildContext& ctx,
                                              std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    SimInclinometerConfig c;
    c.resolution_deg = r.number_in("resolution_deg", false, c.resolution_deg, 0.0, 10.0);
    c.zero_offset_deg = r.number_in("zero_offset_deg", false, c.zero_offset_deg, -45.0, 45.0);
    c.noise_deg = r.number_in("noise_deg", false, c.noise_deg, 0.0, 10.0);
    c.lag_s = r.number_in("lag_s", false, c.lag_s, 0.0, 10.0);
    c.scale_error = r.number_in("scale_error", false, c.scale_error, -0.5, 0.5);
    c.temperature_c = r.number_in("temperature_c", false, c.temperature_c, -60.0, 150.0);
    c.sample_period_s = r.number_in("sample_period_s", false, c.sample_period_s, 1e-5, 10.0);
    c.seed = static_cast<unsigned long long>(r.integer_in("seed", false, 1, 0, 1LL << 53));
    r.reject_unknown();
    return std::make_unique<SimInclinometer>(sim_world(ctx), c);
}

std::unique_ptr<Device> make_sim_environment(const nlohmann::json& j, const std::string& path, BuildContext& ctx,
                                             std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    SimEnvironmentConfig c;
    c.temperature_c = r.number_in("temperature_c", false, c.temperature_c, -40.0, 85.0);
    c.drift_c_per_h = r.number_in("drift_c_per_h", false, c.drift_c_per_h, -20.0, 20.0);
    c.noise_c = r.number_in("noise_c", false, c.noise_c, 0.0, 5.0);
    c.humidity_pct = r.number_in("humidity_pct", false, c.humidity_pct, 0.0, 100.0);
    c.humidity_noise_pct = r.number_in("humidity_noise_pct", false, c.humidity_noise_pct, 0.0, 20.0);
    c.resolution = r.number_in("resolution", false, c.resolution, 0.0, 1.0);
    c.seed = static_cast<unsigned long long>(r.integer_in("seed", false, 3, 0, 1LL << 53));
    r.reject_unknown();
    return std::make_unique<SimEnvironment>(sim_world(ctx), c);
}

std::unique_ptr<Device> make_sim_accelerometer(const nlohmann::json& j, const std::string& path, BuildContext& ctx,
                                               std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    const double period = r.number_in("sample_period_s", false, 0.001, 1e-6, 10.0);
    const auto seed = static_cast<unsigned long long>(r.integer_in("seed", false, 2, 0, 1LL << 53));
    const nlohmann::json* duts = r.array("duts", true);
    r.reject_unknown();
    std::vector<SimDut> out;
    if (duts) {
        if (duts->empty() || duts->size() > kMaxDuts)
            r.error(r.path("duts"), "must list 1 to 8 DUTs, not " + std::to_string(duts->size()));
        for (std::size_t i = 0; i < duts->size() && i < kMaxDuts; ++i) {
            json::ObjectReader d((*duts)[i], r.path("duts") + "[" + std::to_string(i) + "]", errors);
            SimDut s;
            s.name = d.string("name", false, "ch" + std::to_string(i));
            s.model.offset_v = d.number_in("offset_v", false, 2.5, -100.0, 100.0);
            s.model.sensitivity_v_per_g = d.number_in("sensitivity_v_per_g", false, 0.1, 1e-6, 100.0);
            s.model.misalignment_deg = d.number_in("misalignment_deg", false, 0.0, -45.0, 45.0);  // E_x
            s.misalignment_y_deg = d.number_in("misalignment_y_deg", false, 0.0, -45.0, 45.0);
            s.model.nominal_phase_deg = d.number_in("nominal_phase_deg", false, 0.0, -360.0, 360.0);
            s.model.k2_per_g = d.number_in("k2_per_g", false, 0.0, -1.0, 1.0);
            s.model.k3_per_g2 = d.number_in("k3_per_g2", false, 0.0, -1.0, 1.0);
            s.noise_v = d.number_in("noise_v", false, s.noise_v, 0.0, 10.0);
            s.drift_v_per_s = d.number_in("drift_v_per_s", false, 0.0, -1.0, 1.0);
            if (d.json().is_object() && d.json().contains("stuck_v")) s.stuck_v = d.number_in("stuck_v", true, 0.0, -100.0, 100.0);
            if (const nlohmann::json* g = d.object("glitch", false)) {
                json::ObjectReader gr(*g, d.path("glitch"), errors);
                SimDut::Glitch gl;
                gl.at_deg = gr.number_in("at_deg", true, 0.0, -360.0, 360.0);
                gl.v = gr.number_in("v", true, 0.0, -100.0, 100.0);
                gl.samples = static_cast<int>(gr.number_in("samples", false, 1.0, 1.0, 1e6));
                gr.reject_unknown();
                s.glitch = gl;
            }
            d.reject_unknown();
            out.push_back(s);
        }
    }
    return std::make_unique<SimAccelerometer>(sim_world(ctx), std::move(out), period, seed);
}

}  // namespace tiltbench::drv
