#pragma once
// The error every loader and parser throws: it always names the file and the problem.
#include <filesystem>
#include <stdexcept>
#include <string>

namespace fa {

class InputError : public std::runtime_error {
 public:
  InputError(const std::filesystem::path& file, const std::string& problem)
      : std::runtime_error(file.string() + ": " + problem), file_(file) {}
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
};

}  // namespace fa
