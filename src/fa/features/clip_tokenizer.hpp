#pragma once
// CLIP's text tokenizer in C++: byte-level BPE with the merges of bpe_simple_vocab_16e6
// (models.md, "CLIP text encoder and tokenizer"). Written by hand because no Debian package
// provides it; it reproduces the reference ids of ../shared/data/clip/token_vectors.tsv.
//
// Steps, as in CLIP's simple_tokenizer: HTML-unescape twice (the common named entities and
// numeric references), collapse whitespace, strip, lower-case; split with CLIP's pattern
// (special tokens, 's 't 're 've 'm 'll 'd, runs of letters, single digits, runs of other
// non-space characters); map every byte of a piece to a printable code point; merge by BPE
// rank; every word ends with </w>. Letters and digits beyond ASCII are classified with the
// C library's wide-character tables (C.UTF-8), which stand in for Python regex's \p{L} and
// \p{N}; ftfy's text repair is not reproduced.
#include <cstdint>
#include <filesystem>
#include <string>
#include <unordered_map>
#include <vector>

namespace fa::features {

class ClipTokenizer {
 public:
  static constexpr int kStartToken = 49406, kEndToken = 49407, kContextLength = 77;

  /// Reads the merges file (gzip or plain text). Throws fa::InputError naming the file.
  explicit ClipTokenizer(const std::filesystem::path& merges_file);

  /// The BPE ids of a text, without start and end tokens.
  std::vector<int> encode(const std::string& text) const;
  /// Start token, ids, end token; truncated to `context` tokens (the end token kept).
  std::vector<int> tokenize(const std::string& text, int context = kContextLength) const;
  std::size_t vocabularySize() const { return encoder_.size(); }

 private:
  std::vector<std::string> bpe(const std::string& piece) const;  ///< mapped symbols of one piece

  std::unordered_map<std::string, int> encoder_;  ///< symbol -> id
  std::unordered_map<std::string, int> ranks_;    ///< "a b" (symbols joined by a space) -> merge rank
  std::vector<std::string> byte_symbol_;          ///< byte -> its printable code point (UTF-8)
};

}  // namespace fa::features
