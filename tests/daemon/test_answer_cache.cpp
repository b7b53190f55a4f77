// reads::AnswerCache on a real SQLite file: an answer is made once and kept
// until another connection commits; within its byte budget the least
// recently used answer goes first (not all of them), and one larger than
// the budget is given but not kept.
#include <gtest/gtest.h>

#include <map>
#include <string>

#include "reads.hpp"
#include "temp_dir.hpp"
#include "tiltbench/db/store.hpp"

using tiltbench::daemon::reads::AnswerCache;
namespace db = tiltbench::db;

namespace {

struct Counted {
    std::map<std::string, int> made;
    std::function<std::string()> text(const std::string& key, std::size_t bytes) {
        return [this, key, bytes] {
            ++made[key];
            return std::string(bytes, key[0]);
        };
    }
};

}  // namespace

TEST(AnswerCache, KeepsAnAnswerUntilAnotherConnectionCommits) {
    tiltbench::testing_support::TempDir dir("tiltbench-cache");
    auto reader = db::Store::open((dir / "t.db").string());
    auto writer = db::Store::open((dir / "t.db").string());
    AnswerCache cache(reader);
    Counted c;
    EXPECT_EQ(*cache.get("a", c.text("a", 10)), std::string(10, 'a'));
    EXPECT_EQ(*cache.get("a", c.text("a", 10)), std::string(10, 'a'));
    EXPECT_EQ(c.made["a"], 1);
    writer.ensure_station("bench-b");  // a commit of another connection
    EXPECT_EQ(*cache.get("a", c.text("a", 10)), std::string(10, 'a'));
    EXPECT_EQ(c.made["a"], 2) << "made again after the commit";
    EXPECT_EQ(cache.answers(), 1u);
}

TEST(AnswerCache, TheLeastRecentlyUsedGoesFirstWithinTheBudget) {
    tiltbench::testing_support::TempDir dir("tiltbench-cache");
    auto reader = db::Store::open((dir / "t.db").string());
    AnswerCache cache(reader, 100);  // bytes: keys and texts
    Counted c;
    cache.get("a", c.text("a", 39));  // 40 bytes each
    cache.get("b", c.text("b", 39));
    cache.get("a", c.text("a", 39));  // a is now the more recent
    cache.get("c", c.text("c", 39));  // 120 > 100: b goes, a and c stay
    EXPECT_EQ(cache.answers(), 2u);
    EXPECT_EQ(cache.bytes(), 80u);
    cache.get("a", c.text("a", 39));
    cache.get("c", c.text("c", 39));
    EXPECT_EQ(c.made["a"], 1);
    EXPECT_EQ(c.made["c"], 1);
    cache.get("b", c.text("b", 39));
    EXPECT_EQ(c.made["b"], 2) << "b was forgotten";
    // Larger than the whole budget: given, not kept, and nothing else forgotten for it.
    EXPECT_EQ(*cache.get("z", c.text("z", 200)), std::string(200, 'z'));
    EXPECT_EQ(cache.answers(), 2u);
    cache.get("z", c.text("z", 200));
    EXPECT_EQ(c.made["z"], 2);
    EXPECT_LE(cache.bytes(), 100u);
}

TEST(AnswerCache, FindGivesAKeptAnswerOnlyUntilAnotherConnectionCommits) {
    tiltbench::testing_support::TempDir dir("tiltbench-cache");
    auto reader = db::Store::open((dir / "t.db").string());
    auto writer = db::Store::open((dir / "t.db").string());
    AnswerCache cache(reader);
    Counted c;
    EXPECT_EQ(cache.find("a"), nullptr) << "nothing kept yet";
    cache.get("a", c.text("a", 10));
    const auto kept = cache.find("a");
    ASSERT_NE(kept, nullptr);
    EXPECT_EQ(*kept, std::string(10, 'a'));
    writer.ensure_station("bench-b");
    EXPECT_EQ(cache.find("a"), nullptr) << "forgotten at the commit";
    EXPECT_EQ(cache.answers(), 0u);
    EXPECT_EQ(*kept, std::string(10, 'a')) << "an answer already given stays whole";
    const auto n = cache.counts();
    EXPECT_EQ(n.found, 1u);
    EXPECT_EQ(n.made, 1u);
}

// An answer made while another connection commits may be the one before
// the commit or after it: it is given, and not kept.
TEST(AnswerCache, AnAnswerMadeAcrossACommitIsGivenNotKept) {
    tiltbench::testing_support::TempDir dir("tiltbench-cache");
    auto reader = db::Store::open((dir / "t.db").string());
    auto writer = db::Store::open((dir / "t.db").string());
    AnswerCache cache(reader);
    int made = 0;
    const auto across = [&] {
        ++made;
        writer.ensure_station("bench-" + std::to_string(made));  // committed while the answer is made
        return std::string("old");
    };
    EXPECT_EQ(*cache.get("a", across), "old");
    EXPECT_EQ(cache.find("a"), nullptr);
    EXPECT_EQ(cache.answers(), 0u);
    EXPECT_EQ(*cache.get("a", [] { return std::string("new"); }), "new") << "made again, from the records as they are now";
    EXPECT_EQ(*cache.find("a"), "new");
    EXPECT_EQ(made, 1);
}
