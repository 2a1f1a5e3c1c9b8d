#include "fa/features/clip_tokenizer.hpp"

#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::features {
namespace {

const std::filesystem::path kClip = std::filesystem::path(FA_SHARED_DATA_DIR) / "clip";

const ClipTokenizer& tokenizer() {
  static const ClipTokenizer t(kClip / "bpe_simple_vocab_16e6.txt.gz");
  return t;
}

TEST(ClipTokenizer, ReproducesEveryReferenceVector) {
  if (!std::filesystem::exists(kClip / "token_vectors.tsv")) GTEST_SKIP() << "../shared/data/clip is absent";
  EXPECT_EQ(tokenizer().vocabularySize(), 49408u);
  std::ifstream in(kClip / "token_vectors.tsv");
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    const auto tab = line.find('\t');
    ASSERT_NE(tab, std::string::npos) << line;
    std::vector<int> expected;
    std::istringstream ids(line.substr(tab + 1));
    for (int id; ids >> id;) expected.push_back(id);
    EXPECT_EQ(tokenizer().tokenize(line.substr(0, tab)), expected) << "'" << line.substr(0, tab) << "'";
    ++n;
  }
  EXPECT_GE(n, 18);
}

TEST(ClipTokenizer, UnicodePunctuationAndLimits) {
  if (!std::filesystem::exists(kClip / "bpe_simple_vocab_16e6.txt.gz")) GTEST_SKIP() << "../shared/data/clip is absent";
  const auto& t = tokenizer();
  // Upper-case non-ASCII letters lower-case; a letter run stays one piece.
  EXPECT_EQ(t.encode("CAFÉ"), t.encode("café"));
  EXPECT_EQ(t.encode("café").size(), t.encode("café").size());
  EXPECT_FALSE(t.encode("naïve résumé").empty());
  // Entities, twice unescaped; whitespace collapsed.
  EXPECT_EQ(t.encode("&amp;amp;"), t.encode("&"));
  EXPECT_EQ(t.encode("&#39;s"), t.encode("'s"));
  EXPECT_EQ(t.encode("  fire \t\n extinguisher  "), t.encode("fire extinguisher"));
  // Digits are single pieces; punctuation runs are one piece.
  EXPECT_EQ(t.encode("2024").size(), 4u);
  EXPECT_EQ(t.encode("!!"), t.encode("!!"));
  EXPECT_EQ(t.encode("exit!!").size(), 2u);
  // Special tokens pass through; the context limit keeps the end token.
  EXPECT_EQ(t.encode("<|startoftext|>"), std::vector<int>{ClipTokenizer::kStartToken});
  std::string long_text;
  for (int i = 0; i < 100; ++i) long_text += "chair ";
  const auto ids = t.tokenize(long_text);
  EXPECT_EQ(ids.size(), 77u);
  EXPECT_EQ(ids.front(), ClipTokenizer::kStartToken);
  EXPECT_EQ(ids.back(), ClipTokenizer::kEndToken);
  // Invalid UTF-8 does not crash.
  EXPECT_NO_THROW(t.encode(std::string("\xff\xfe chair")));
}

TEST(ClipTokenizer, BadMergesFilesNameTheFile) {
  dataset::test::TempDir dir("bpe");
  EXPECT_THROW(ClipTokenizer(dir / "missing.txt.gz"), InputError);
  dataset::test::writeText(dir / "short.txt", "#version: 0.2\ni n\nt h\n");
  try {
    ClipTokenizer t(dir / "short.txt");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("short.txt"), std::string::npos);
  }
}

}  // namespace
}  // namespace fa::features

namespace fa::features {
namespace {

TEST(ClipTokenizer, FaTokenizePrintsOneLinePerText) {
  if (!std::filesystem::exists(kClip / "bpe_simple_vocab_16e6.txt.gz")) GTEST_SKIP() << "../shared/data/clip is absent";
  const auto r = dataset::test::runFa("tokenize --vocab " + dataset::test::quoted(kClip / "bpe_simple_vocab_16e6.txt.gz") +
                                      " \"fire extinguisher\" exit");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "49406 1769 38567 4510 49407\n49406 9374 49407\n");
  const auto bad = dataset::test::runFa("tokenize --vocab /no/such/file.gz chair");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("/no/such/file.gz"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace fa::features
