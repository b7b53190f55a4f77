// The event stream's count of clients (daemon/api/events.hpp): a client's
// place is taken where it is counted, before its sink comes, because the
// server opens each connection's stream on that connection's own loop.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "events.hpp"

using namespace tiltbench::daemon;

namespace {

class Kept final : public tiltbench::daemon::http::Sink {
public:
    bool push(std::string text) override {
        texts.push_back(std::move(text));
        return true;
    }
    bool alive() const override { return true; }
    std::vector<std::string> texts;
};

}  // namespace

// Two answers counted, neither opened yet (their loops have not come to
// it): a third is refused, as it is once they are open.
TEST(Events, AStreamAnsweredButNotYetOpenHoldsItsPlace) {
    Events events(2);
    auto a = events.stream(std::nullopt), b = events.stream(std::nullopt);
    ASSERT_EQ(a.status, 200);
    ASSERT_EQ(b.status, 200);
    const auto c = events.stream(std::nullopt);
    EXPECT_EQ(c.status, 503) << c.body;
    EXPECT_NE(c.body.find("has 2 clients"), std::string::npos) << c.body;
    auto sa = std::make_shared<Kept>(), sb = std::make_shared<Kept>();
    a.open(sa);
    b.open(sb);
    EXPECT_EQ(events.clients(), 2u);
    EXPECT_EQ(events.stream(std::nullopt).status, 503) << "open, they still hold their places";
    events.emit("progress", {{"point", 1}});
    EXPECT_EQ(sa->texts.size(), 1u);
    EXPECT_EQ(sb->texts.size(), 1u);
}

// An answer dropped without being opened (its client went first) gives its
// place back; one opened keeps it when the answer goes.
TEST(Events, AnAnswerDroppedUnopenedGivesItsPlaceBack) {
    Events events(1);
    {
        const auto a = events.stream(std::nullopt);
        ASSERT_EQ(a.status, 200);
        EXPECT_EQ(events.stream(std::nullopt).status, 503);
    }
    auto b = events.stream(std::nullopt);
    ASSERT_EQ(b.status, 200) << b.body;
    b.open(std::make_shared<Kept>());
    b = {};  // the server drops the answer once it has opened it
    EXPECT_EQ(events.stream(std::nullopt).status, 503) << "the open client has the place";
}
