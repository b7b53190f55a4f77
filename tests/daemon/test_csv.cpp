// Sweep CSV parsing and analyze_csv: every bad input names file, line, problem.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "synth.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/csv.hpp"

using namespace tiltbench;
using namespace tiltbench::daemon;

namespace {
std::string sweep_csv(const std::string& header = "angle_deg,output_v", double e_deg = 0.42) {
    std::string s = "# a comment\n" + header + "\n";
    const auto c = synth::synth_channel(synth::paper_sensor(e_deg), -110, 90, 1, 0.002, 3);
    for (std::size_t i = 0; i < c.angle_deg.size(); ++i)
        s += std::to_string(c.angle_deg[i]) + "," + std::to_string(c.output_v[i]) + "\n";
    return s;
}
std::string error_of(const std::string& text, AnalyzeRequest rq = {}) {
    rq.source = "s.csv";
    auto out = analyze_csv(text, rq);
    EXPECT_FALSE(out.report);
    return out.error;
}
}  // namespace

TEST(Csv, CommentsBlankLinesCrlfAndSpaces) {
    auto p = parse_csv("# c\n\n angle_deg , output_v \r\n1, 2\r\n# mid comment\n3 ,4\n", "f.csv");
    ASSERT_TRUE(p.table) << p.error;
    EXPECT_EQ(p.table->header[1], "output_v");
    EXPECT_EQ(p.table->header_line, 3u);
    ASSERT_EQ(p.table->row_count(), 2u);
    EXPECT_EQ(p.table->row_lines[1], 6u);
    auto col = numeric_column(*p.table, 1, "f.csv");
    ASSERT_TRUE(col.error.empty());
    EXPECT_EQ(col.values[1], 4.0);
}

TEST(Csv, RaggedRowNamesTheLine) {
    auto p = parse_csv("angle_deg,output_v\n1,2\n3\n", "f.csv");
    EXPECT_FALSE(p.table);
    EXPECT_EQ(p.error, "f.csv:3: ragged row: 1 field(s), the header has 2");
}

TEST(Csv, HeaderProblems) {
    EXPECT_EQ(parse_csv("# only comments\n", "f.csv").error,
              "f.csv: no header row (the file is empty or only comments)");
    EXPECT_EQ(parse_csv("", "f.csv").error, "f.csv: no header row (the file is empty or only comments)");
    EXPECT_EQ(parse_csv("a,,b\n", "f.csv").error, "f.csv:1: header field 2 is empty");
    EXPECT_EQ(parse_csv("a,b,a\n", "f.csv").error, "f.csv:1: column 'a' appears twice in the header");
    EXPECT_NE(parse_csv(std::string("a,b\n1,\0", 7), "f.csv").error.find("NUL"), std::string::npos);
}

TEST(Csv, NumbersAreStrict) {
    auto p = parse_csv("angle_deg,output_v\n1,2.5\n2,abc\n", "f.csv");
    ASSERT_TRUE(p.table);
    EXPECT_EQ(numeric_column(*p.table, 1, "f.csv").error, "f.csv:3: column output_v: 'abc' is not a number");
    p = parse_csv("angle_deg,output_v\n1,2.5x\n", "f.csv");
    EXPECT_EQ(numeric_column(*p.table, 1, "f.csv").error, "f.csv:2: column output_v: '2.5x' is not a number");
    p = parse_csv("angle_deg,output_v\n1,nan\n", "f.csv");
    EXPECT_EQ(numeric_column(*p.table, 1, "f.csv").error, "f.csv:2: column output_v: 'nan' is not a finite number");
    p = parse_csv("angle_deg,output_v\n1,-inf\n", "f.csv");
    EXPECT_NE(numeric_column(*p.table, 1, "f.csv").error.find("not a finite number"), std::string::npos);
    p = parse_csv("angle_deg,output_v\n1,\n", "f.csv");
    EXPECT_EQ(numeric_column(*p.table, 1, "f.csv").error, "f.csv:2: column output_v: is empty");
    p = parse_csv("angle_deg,output_v\n+1.5e1,-2E-3\n", "f.csv");
    auto c = numeric_column(*p.table, 0, "f.csv");
    ASSERT_TRUE(c.error.empty()) << c.error;
    EXPECT_EQ(c.values[0], 15.0);
}

TEST(AnalyzeCsv, AnalysesTheDefaultColumn) {
    AnalyzeRequest rq;
    rq.source = "s.csv";
    rq.suite.bootstrap.replicates = 20;
    auto out = analyze_csv(sweep_csv(), rq);
    ASSERT_TRUE(out.report) << out.error;
    ASSERT_EQ(out.report->channels.size(), 1u);
    EXPECT_EQ(out.report->channels[0].column, "output_v");
    EXPECT_EQ(out.report->points, 201u);
    const auto* sine = out.report->channels[0].analysis.find("sine_fit");
    ASSERT_TRUE(sine && sine->ok());
    EXPECT_NEAR(sine->misalignment_deg, 0.42, 4 * sine->uncertainty_deg);
}

TEST(AnalyzeCsv, MissingColumns) {
    EXPECT_EQ(error_of("angle,output_v\n1,2\n"), "s.csv:1: no column 'angle_deg' in the header");
    EXPECT_EQ(error_of(sweep_csv("angle_deg,out")), "s.csv:2: no column 'output_v' in the header");
    AnalyzeRequest rq;
    rq.columns = {"ch2_v"};
    EXPECT_EQ(error_of(sweep_csv(), rq), "s.csv:2: no column 'ch2_v' in the header");
    rq.columns = {"all"};
    EXPECT_EQ(error_of(sweep_csv("angle_deg,out"), rq),
              "s.csv:2: --column all: no output column (a name ending in _v) in the header");
}

TEST(AnalyzeCsv, TooFewPointsAndFlatSignal) {
    EXPECT_EQ(error_of("angle_deg,output_v\n1,2\n2,2.1\n3,2.2\n"),
              "s.csv: column output_v: 3 distinct angle(s), at least 5 are needed");
    EXPECT_EQ(error_of("angle_deg,output_v\n-90,2.09\n-45,2.09\n0,2.09\n45,2.09\n90,2.09\n"),
              "s.csv: column output_v: the signal is flat (every output is 2.09 V): no sensitivity to fit");
}

TEST(AnalyzeCsv, BadDeviationNamesItsLine) {
    EXPECT_EQ(error_of("angle_deg,output_v,output_v_std\n-90,1.9,0.002\n-45,1.93,0.002\n0,2,0\n45,2.07,0.002\n"
                       "90,2.1,0.002\n"),
              "s.csv:4: column output_v: point 3: output standard deviation 0 V is not a positive number");
}

TEST(AnalyzeCsv, AllColumnsWithDeviationsAndExtraColumns) {
    // Three channels, one inverted (phase 180 given for all would be wrong, so
    // only check they run), deviations for one, a text column ignored.
    std::string text = "angle_deg,ma6_v,ma7_v,ma7_v_std,ma7_v_n,operator\n";
    const auto c6 = synth::synth_channel(synth::paper_sensor(0.42), -110, 90, 1, 0.002, 1);
    const auto c7 = synth::synth_channel(synth::paper_sensor(0.74), -110, 90, 1, 0.002, 2);
    for (std::size_t i = 0; i < c6.angle_deg.size(); ++i)
        text += std::to_string(c6.angle_deg[i]) + "," + std::to_string(c6.output_v[i]) + "," +
                std::to_string(c7.output_v[i]) + ",0.008,16,alice\n";
    AnalyzeRequest rq;
    rq.source = "three.csv";
    rq.columns = {"all"};
    rq.suite.bootstrap.replicates = 10;
    auto out = analyze_csv(text, rq);
    ASSERT_TRUE(out.report) << out.error;
    ASSERT_EQ(out.report->channels.size(), 2u);
    EXPECT_EQ(out.report->channels[1].column, "ma7_v");
    const auto* s7 = out.report->channels[1].analysis.find("sine_fit");
    ASSERT_TRUE(s7->ok());
    // The std and n columns were read and judged: one noise level, so the fit is unweighted and says why.
    EXPECT_FALSE(s7->fit->chi2_per_dof);
    const auto& notes7 = out.report->channels[1].analysis.notes;
    EXPECT_TRUE(std::any_of(notes7.begin(), notes7.end(), [](const std::string& n) {
        return n.find("agree with one noise level") != std::string::npos;
    }));
    EXPECT_NEAR(s7->misalignment_deg, 0.74, 4 * s7->uncertainty_deg);
}

// RFC 4180 fields: what csv_field writes (a serial with a comma or a quote),
// parse_csv reads back exactly; a quote left open names its line and column.
TEST(Csv, QuotedFieldsRoundTripAndAnOpenQuoteIsAnError) {
    const std::vector<std::string> names = {"SN,1_v", "SN\"2_v", " padded_v", "plain_v", ""};
    EXPECT_EQ(csv_field("plain_v"), "plain_v");
    EXPECT_EQ(csv_field("SN,1_v"), "\"SN,1_v\"");
    EXPECT_EQ(csv_field("SN\"2_v"), "\"SN\"\"2_v\"");
    EXPECT_EQ(csv_field(" padded_v"), "\" padded_v\"");
    std::string text = "# a comment, with \"quotes\"\nangle_deg";
    for (std::size_t i = 0; i + 1 < names.size(); ++i) text += "," + csv_field(names[i]);
    text += "\n1.5, \"2\" ,3,4,5\n";
    const auto p = parse_csv(text, "q.csv");
    ASSERT_TRUE(p.table) << p.error;
    EXPECT_EQ(p.table->header, (std::vector<std::string>{"angle_deg", "SN,1_v", "SN\"2_v", " padded_v", "plain_v"}));
    EXPECT_EQ(p.table->cell(0, 1), "2");
    EXPECT_EQ(p.table->column("SN\"2_v"), 2);
    for (const auto& [bad, said] : std::vector<std::pair<std::string, std::string>>{
             {"a,\"b\nc,d\n", "q.csv:1: the quote opened at character 3 is not closed on its line"},
             {"a,\"b\"x\n", "q.csv:1: character 6 follows a quoted field but is not a comma"},
             {"a,b\n1,\"2\n", "q.csv:2: the quote opened at character 3 is not closed on its line"}}) {
        const auto e = parse_csv(bad, "q.csv");
        EXPECT_FALSE(e.table) << bad;
        EXPECT_EQ(e.error, said) << bad;
    }
}

// CSV injection (issue 29, OWASP): a cell beginning with =, +, -, @, a tab or a CR is prefixed with ' unless it is a
// number; quoting for RFC 4180 comes after.
TEST(Csv, AFormulaIsWrittenAsTextAndANumberStaysANumber) {
    using tiltbench::daemon::csv_field;
    using tiltbench::daemon::spreadsheet_safe_text;
    EXPECT_EQ(csv_field("=1+1"), "'=1+1");
    EXPECT_EQ(csv_field("+cmd|' /C calc'!A0"), "'+cmd|' /C calc'!A0");
    EXPECT_EQ(csv_field("-2+3"), "'-2+3");
    EXPECT_EQ(csv_field("@SUM(A1:A9)"), "'@SUM(A1:A9)");
    EXPECT_EQ(csv_field("\t=1"), "'\t=1");  // the tab is no longer at an end: no quotes needed
    EXPECT_EQ(csv_field("\r=1"), "\"'\r=1\"");
    EXPECT_EQ(csv_field("=HYPERLINK(\"http://x\",\"y\")_v"), "\"'=HYPERLINK(\"\"http://x\"\",\"\"y\"\")_v\"");
    EXPECT_EQ(csv_field("--1"), "'--1");
    EXPECT_EQ(csv_field("-"), "'-");
    for (const char* number : {"-0.42", "+1", "-1e-05", "-12345", "0", "2.09"}) EXPECT_EQ(csv_field(number), number);
    EXPECT_EQ(csv_field("MA6"), "MA6");
    EXPECT_EQ(csv_field("a=b"), "a=b");  // only the first character counts
    EXPECT_EQ(spreadsheet_safe_text("lot x, =1+1,@a,-3"), "lot x, '=1+1,'@a,-3");
}
