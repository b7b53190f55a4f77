// The REST request parsing, apart from HTTP: ids, bodies, paging, lot
// queries; each refusal names the field and the problem.
#include <gtest/gtest.h>

#include <map>

#include "tiltbench/daemon/requests.hpp"

using namespace tiltbench::daemon;

namespace {
requests::Query query(std::map<std::string, std::string> m) {
    return [m](const std::string& k) -> std::optional<std::string> {
        const auto it = m.find(k);
        if (it == m.end()) return std::nullopt;
        return it->second;
    };
}
}  // namespace

TEST(Requests, IdsAreOneToEighteenDigits) {
    EXPECT_EQ(requests::id_of("42"), 42);
    EXPECT_EQ(requests::id_of("999999999999999999"), 999999999999999999LL);
    for (const char* bad : {"", "-1", "+1", "1e3", " 1", "0x10", "9999999999999999999", "１"})
        EXPECT_FALSE(requests::id_of(bad)) << bad;
}

// Regression: offset was an int: 4294967296 wrapped to 0 and
// 999999999999999999 was echoed as -1486618625.
TEST(Requests, PagingKeepsSixtyFourBitOffsetsOrRefusesThem) {
    auto p = requests::page(query({{"offset", "4294967296"}, {"limit", "7"}}));
    ASSERT_TRUE(p.value) << p.error;
    EXPECT_EQ(p.value->offset, 4294967296LL);
    EXPECT_EQ(p.value->limit, 7);
    p = requests::page(query({{"offset", "9007199254740992"}}));
    ASSERT_TRUE(p.value);
    EXPECT_EQ(p.value->offset, 9007199254740992LL);
    p = requests::page(query({{"offset", "999999999999999999"}}));
    ASSERT_FALSE(p.value);
    EXPECT_EQ(p.error, "offset must be a whole number from 0 to 9007199254740992");
    for (const char* bad : {"0", "1001", "-5", "x"}) {
        p = requests::page(query({{"limit", bad}}));
        ASSERT_FALSE(p.value) << bad;
        EXPECT_EQ(p.error, "limit must be a whole number from 1 to 1000");
    }
    p = requests::page(query({}));
    ASSERT_TRUE(p.value);
    EXPECT_EQ(p.value->limit, requests::kDefaultPageLimit);
    EXPECT_EQ(p.value->offset, 0);
}

TEST(Requests, SweepBodyEveryErrorAtOnceWithItsField) {
    auto r = requests::sweep_request(R"({"devices": ["A", 3], "lot": 5, "colour": "red"})");
    ASSERT_FALSE(r.value);
    EXPECT_NE(r.error.find("devices[1]: must be a serial (a non-empty string) or null (an empty slot)"), std::string::npos)
        << r.error;
    EXPECT_NE(r.error.find("lot"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("part_number"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("colour"), std::string::npos) << r.error;
    r = requests::sweep_request("{not json");
    ASSERT_FALSE(r.value);
    EXPECT_EQ(r.code, "malformed_json");
    r = requests::sweep_request("[1]");
    ASSERT_FALSE(r.value);
    EXPECT_EQ(r.error, "the request body must be a JSON object");
    r = requests::sweep_request(R"({"devices": ["A"], "lot": "L", "part_number": "P", "partner": 18446744073709551615})");
    ASSERT_FALSE(r.value);
    EXPECT_NE(r.error.find("partner"), std::string::npos) << r.error;
    r = requests::sweep_request(R"({"devices": ["A", "B"], "lot": "L", "part_number": "P", "orientation": 180, "partner": 3})");
    ASSERT_TRUE(r.value) << r.error;
    EXPECT_EQ(r.value->devices.size(), 2u);
    EXPECT_EQ(r.value->orientation_deg, 180);
    EXPECT_EQ(r.value->partner_run, 3);
}

TEST(Requests, PromptActionIsDoneOrAbort) {
    EXPECT_EQ(requests::prompt_action(R"({"action": "done"})").value, "done");
    EXPECT_EQ(requests::prompt_action(R"({"action": "abort"})").value, "abort");
    const auto r = requests::prompt_action(R"({"action": "maybe"})");
    ASSERT_FALSE(r.value);
    EXPECT_NE(r.error.find("action"), std::string::npos) << r.error;
}

TEST(Requests, LotQueryNamesTheBadParameter) {
    auto q = requests::lot_query(query({}));
    ASSERT_TRUE(q.value);
    EXPECT_EQ(q.value->estimators.size(), 6u);  // the five methods and reversal
    EXPECT_EQ(q.value->estimators.back(), "reversal");
    EXPECT_EQ(q.value->outlier_z, 3.5);
    q = requests::lot_query(query({{"estimator", "sine_fit"}, {"z", "2.5"}, {"from", "2026-12-01"}, {"to", "2026-12-15T03:04:05.000Z"}}));
    ASSERT_TRUE(q.value) << q.error;
    EXPECT_EQ(q.value->estimators, std::vector<std::string>{"sine_fit"});
    EXPECT_EQ(q.value->outlier_z, 2.5);
    EXPECT_EQ(q.value->range.from_utc, "2026-12-01");
    EXPECT_EQ(q.value->range.to_utc, "2026-12-15T03:04:05.000Z");
    // An until bound takes in all of what it names; since/until are the names, from/to their old ones.
    q = requests::lot_query(query({{"since", "2026-12"}, {"until", "2026-12-15"}}));
    ASSERT_TRUE(q.value) << q.error;
    EXPECT_EQ(q.value->range.from_utc, "2026-12");
    EXPECT_EQ(q.value->range.to_utc, "2026-12-15T99:99:99.999Z");
    EXPECT_GT(std::string("2026-12-15T23:59:59.999Z"), std::string("2026-12-15"));
    EXPECT_LT(std::string("2026-12-15T23:59:59.999Z"), q.value->range.to_utc);
    for (const auto& [key, bad, said] : std::vector<std::tuple<std::string, std::string, std::string>>{
             {"estimator", "median", "unknown estimator 'median'"},
             {"z", "3x", "z must be a number in (0, 100)"},
             {"z", "nan", "z must be a number in (0, 100)"},
             {"z", "1e999", "z must be a number in (0, 100)"},
             {"k", "3", "outliers are found by the robust modified z-score"},
             {"until", "tomorrow", "until must be a UTC time"},
             {"from", "yesterday", "from must be a UTC time"},
             {"to", "2026-12-15' OR 1=1", "to must be a UTC time"}}) {
        q = requests::lot_query(query({{key, bad}}));
        ASSERT_FALSE(q.value) << key << "=" << bad;
        EXPECT_NE(q.error.find(said), std::string::npos) << q.error;
    }
}
