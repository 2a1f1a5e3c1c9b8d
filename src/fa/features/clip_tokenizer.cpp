#include "fa/features/clip_tokenizer.hpp"

#include <zlib.h>

#include <algorithm>
#include <climits>
#include <clocale>
#include <cwctype>
#include <limits>
#include <mutex>

#include <fmt/format.h>

#include "fa/core/error.hpp"

namespace fa::features {
namespace {

std::string utf8(char32_t c) {
  std::string s;
  if (c < 0x80) {
    s += char(c);
  } else if (c < 0x800) {
    s += char(0xC0 | (c >> 6)), s += char(0x80 | (c & 0x3F));
  } else if (c < 0x10000) {
    s += char(0xE0 | (c >> 12)), s += char(0x80 | ((c >> 6) & 0x3F)), s += char(0x80 | (c & 0x3F));
  } else {
    s += char(0xF0 | (c >> 18)), s += char(0x80 | ((c >> 12) & 0x3F)), s += char(0x80 | ((c >> 6) & 0x3F)),
        s += char(0x80 | (c & 0x3F));
  }
  return s;
}

/// Code points of a UTF-8 string (invalid bytes pass through as U+FFFD).
std::u32string decode(const std::string& s) {
  std::u32string out;
  for (std::size_t i = 0; i < s.size();) {
    const auto b = static_cast<unsigned char>(s[i]);
    int n = b < 0x80 ? 1 : (b >> 5) == 6 ? 2 : (b >> 4) == 14 ? 3 : (b >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + std::size_t(n) > s.size()) {
      out += U'\uFFFD';
      ++i;
      continue;
    }
    char32_t c = n == 1 ? b : n == 2 ? (b & 0x1F) : n == 3 ? (b & 0x0F) : (b & 0x07);
    for (int k = 1; k < n; ++k) c = (c << 6) | (static_cast<unsigned char>(s[i + std::size_t(k)]) & 0x3F);
    out += c;
    i += std::size_t(n);
  }
  return out;
}

std::string encodeUtf8(const std::u32string& s) {
  std::string out;
  for (char32_t c : s) out += utf8(c);
  return out;
}

/// The wide-character tables are those of the C.UTF-8 locale (set once for LC_CTYPE).
void useUtf8Ctype() {
  static std::once_flag once;
  std::call_once(once, [] { std::setlocale(LC_CTYPE, "C.UTF-8"); });
}
bool isLetter(char32_t c) { return c < 0x80 ? std::isalpha(int(c)) != 0 : std::iswalpha(wint_t(c)) != 0; }
bool isNumber(char32_t c) { return c < 0x80 ? (c >= '0' && c <= '9') : std::iswdigit(wint_t(c)) != 0; }
bool isSpace(char32_t c) { return c < 0x80 ? std::isspace(int(c)) != 0 : std::iswspace(wint_t(c)) != 0; }

/// HTML entities of html.unescape that text prompts meet: the named ones below and numeric
/// references.
std::u32string unescapeHtml(const std::u32string& s) {
  static const std::pair<const char32_t*, char32_t> kNamed[] = {
      {U"amp", U'&'}, {U"lt", U'<'}, {U"gt", U'>'}, {U"quot", U'"'}, {U"apos", U'\''}, {U"nbsp", U'\u00A0'},
      {U"copy", U'\u00A9'}, {U"reg", U'\u00AE'}, {U"deg", U'\u00B0'}, {U"eacute", U'\u00E9'}};
  std::u32string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] != U'&') {
      out += s[i];
      continue;
    }
    const std::size_t semi = s.find(U';', i);
    bool done = false;
    if (semi != std::u32string::npos && semi - i <= 10) {
      const std::u32string name = s.substr(i + 1, semi - i - 1);
      if (!name.empty() && name[0] == U'#') {
        const bool hex = name.size() > 1 && (name[1] == U'x' || name[1] == U'X');
        char32_t v = 0;
        bool ok = name.size() > (hex ? 2u : 1u);
        for (std::size_t k = hex ? 2 : 1; k < name.size() && ok; ++k) {
          const char32_t d = name[k];
          int digit = d >= U'0' && d <= U'9' ? int(d - U'0') : hex && d >= U'a' && d <= U'f' ? int(d - U'a' + 10)
                                                        : hex && d >= U'A' && d <= U'F' ? int(d - U'A' + 10) : -1;
          ok = digit >= 0 && v < 0x110000;
          v = v * (hex ? 16 : 10) + char32_t(std::max(digit, 0));
        }
        if (ok && v > 0 && v < 0x110000) out += v, done = true;
      } else {
        for (const auto& [n, c] : kNamed)
          if (name == n) {
            out += c;
            done = true;
            break;
          }
      }
    }
    if (done) i = semi;
    else out += s[i];
  }
  return out;
}

std::string readMerges(const std::filesystem::path& file) {
  gzFile f = gzopen(file.c_str(), "rb");  // reads plain text files too
  if (!f) throw InputError(file, "cannot open the BPE merges file");
  std::string text;
  char buf[1 << 16];
  int n;
  while ((n = gzread(f, buf, sizeof(buf))) > 0) text.append(buf, std::size_t(n));
  const bool failed = n < 0;
  gzclose(f);
  if (failed) throw InputError(file, "not a readable gzip file (truncated or corrupt)");
  return text;
}

}  // namespace

ClipTokenizer::ClipTokenizer(const std::filesystem::path& file) {
  useUtf8Ctype();
  // Bytes to printable code points (CLIP's bytes_to_unicode): printable Latin-1 bytes map
  // to themselves, the others to 256, 257, ... in byte order. The vocabulary lists them in
  // that order: the printable ones first.
  std::vector<int> order;
  byte_symbol_.assign(256, "");
  for (int b = '!'; b <= '~'; ++b) order.push_back(b);
  for (int b = 0xA1; b <= 0xAC; ++b) order.push_back(b);
  for (int b = 0xAE; b <= 0xFF; ++b) order.push_back(b);
  std::vector<char32_t> cp(256, 0);
  for (int b : order) cp[std::size_t(b)] = char32_t(b);
  int extra = 0;
  for (int b = 0; b < 256; ++b)
    if (std::find(order.begin(), order.end(), b) == order.end()) order.push_back(b), cp[std::size_t(b)] = char32_t(256 + extra++);
  for (int b = 0; b < 256; ++b) byte_symbol_[std::size_t(b)] = utf8(cp[std::size_t(b)]);
  std::vector<std::string> vocab;
  for (int b : order) vocab.push_back(byte_symbol_[std::size_t(b)]);
  for (int b : order) vocab.push_back(byte_symbol_[std::size_t(b)] + "</w>");
  // Merges: the lines after the header, 49152 - 256 - 2 of them.
  const std::string text = readMerges(file);
  std::vector<std::string> lines;
  for (std::size_t start = 0; start <= text.size();) {
    const std::size_t end = text.find('\n', start);
    lines.push_back(text.substr(start, end == std::string::npos ? std::string::npos : end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  constexpr std::size_t kMerges = 49152 - 256 - 2;
  if (lines.size() < kMerges + 1)
    throw InputError(file, fmt::format("has {} lines; CLIP's merges need {} after the header", lines.size(), kMerges));
  for (std::size_t r = 0; r < kMerges; ++r) {
    const std::string& l = lines[r + 1];
    const auto sp = l.find(' ');
    if (sp == std::string::npos || sp == 0 || sp + 1 >= l.size())
      throw InputError(file, fmt::format("line {}: expected two symbols separated by a space", r + 2));
    ranks_.emplace(l, int(r));
    vocab.push_back(l.substr(0, sp) + l.substr(sp + 1));
  }
  vocab.push_back("<|startoftext|>");
  vocab.push_back("<|endoftext|>");
  for (std::size_t i = 0; i < vocab.size(); ++i) encoder_.emplace(vocab[i], int(i));
}

std::vector<std::string> ClipTokenizer::bpe(const std::string& piece) const {
  std::vector<std::string> word;
  for (unsigned char b : piece) word.push_back(byte_symbol_[b]);
  if (word.empty()) return word;
  word.back() += "</w>";
  while (word.size() > 1) {
    int best = std::numeric_limits<int>::max();
    std::size_t at = 0;
    for (std::size_t i = 0; i + 1 < word.size(); ++i) {
      const auto it = ranks_.find(word[i] + " " + word[i + 1]);
      if (it != ranks_.end() && it->second < best) best = it->second, at = i;
    }
    if (best == std::numeric_limits<int>::max()) break;
    // Merge every occurrence of that pair, left to right.
    const std::string a = word[at], b = word[at + 1];
    std::vector<std::string> next;
    for (std::size_t i = 0; i < word.size();) {
      if (i + 1 < word.size() && word[i] == a && word[i + 1] == b) {
        next.push_back(a + b);
        i += 2;
      } else {
        next.push_back(word[i++]);
      }
    }
    word.swap(next);
  }
  return word;
}

std::vector<int> ClipTokenizer::encode(const std::string& raw) const {
  // Clean: unescape twice, collapse whitespace, strip, lower-case.
  std::u32string t = unescapeHtml(unescapeHtml(decode(raw)));
  std::u32string s;
  for (char32_t c : t) {
    if (isSpace(c)) {
      if (!s.empty() && s.back() != U' ') s += U' ';
    } else {
      s += c < 0x80 ? char32_t(std::tolower(int(c))) : char32_t(std::towlower(wint_t(c)));
    }
  }
  if (!s.empty() && s.back() == U' ') s.pop_back();
  // Split with CLIP's pattern, alternatives in its order.
  static const std::u32string kSpecial[] = {U"<|startoftext|>", U"<|endoftext|>"};
  static const std::u32string kContractions[] = {U"'s", U"'t", U"'re", U"'ve", U"'m", U"'ll", U"'d"};
  std::vector<int> ids;
  auto emit = [&](const std::u32string& piece, bool special) {
    const std::string p = encodeUtf8(piece);
    if (special) {
      ids.push_back(encoder_.at(p));
      return;
    }
    for (const auto& sym : bpe(p)) {
      const auto it = encoder_.find(sym);
      if (it != encoder_.end()) ids.push_back(it->second);
    }
  };
  for (std::size_t i = 0; i < s.size();) {
    bool matched = false;
    for (const auto& sp : kSpecial)
      if (s.compare(i, sp.size(), sp) == 0) {
        emit(sp, true);
        i += sp.size();
        matched = true;
        break;
      }
    if (matched) continue;
    for (const auto& c : kContractions)
      if (s.compare(i, c.size(), c) == 0) {
        emit(c, false);
        i += c.size();
        matched = true;
        break;
      }
    if (matched) continue;
    const char32_t c = s[i];
    std::size_t j = i + 1;
    if (isLetter(c)) {
      while (j < s.size() && isLetter(s[j])) ++j;
    } else if (isNumber(c)) {
      // a single digit
    } else if (isSpace(c)) {
      ++i;
      continue;
    } else {
      while (j < s.size() && !isLetter(s[j]) && !isNumber(s[j]) && !isSpace(s[j])) ++j;
    }
    emit(s.substr(i, j - i), false);
    i = j;
  }
  return ids;
}

std::vector<int> ClipTokenizer::tokenize(const std::string& text, int context) const {
  std::vector<int> out{kStartToken};
  const auto ids = encode(text);
  out.insert(out.end(), ids.begin(), ids.end());
  if (context > 1 && int(out.size()) >= context) out.resize(std::size_t(context - 1));
  out.push_back(kEndToken);
  return out;
}

}  // namespace fa::features
