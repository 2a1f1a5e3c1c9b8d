#include "fa/core/progress.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>

#include <fmt/format.h>

namespace fa {

Progress::Progress(std::string label, std::size_t total, std::string unit, double interval_s)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total), interval_s_(interval_s),
      tty_(isatty(fileno(stderr))), start_(std::chrono::steady_clock::now()), last_print_(start_) {
  if (!tty_) interval_s_ = std::max(interval_s_, 5.0);
}

void Progress::update(std::size_t done) {
  last_done_ = done;
  const auto now = std::chrono::steady_clock::now();
  if (std::chrono::duration<double>(now - last_print_).count() < interval_s_) return;
  last_print_ = now;
  print(done, false);
}

void Progress::note(const std::string& message) {
  if (tty_) std::fprintf(stderr, "\r\033[K");
  std::fprintf(stderr, "[%s] %s\n", label_.c_str(), message.c_str());
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  print(last_done_, true);
}

void Progress::print(std::size_t done, bool final) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? done / elapsed : 0.0;
  std::string line;
  if (final) {
    line = fmt::format("[{}] {}/{} {} in {:.1f} s ({:.1f} {}/s)", label_, done, total_, unit_, elapsed, rate, unit_);
  } else {
    const double eta = rate > 0 ? (total_ - done) / rate : 0.0;
    line = fmt::format("[{}] {}/{} {} ({:.0f}%), {:.1f} {}/s, ETA {:.0f} s", label_, done, total_, unit_,
                       total_ ? 100.0 * done / total_ : 100.0, rate, unit_, eta);
  }
  if (tty_) std::fprintf(stderr, "\r\033[K%s%s", line.c_str(), final ? "\n" : "");
  else std::fprintf(stderr, "%s\n", line.c_str());
  std::fflush(stderr);
}

std::size_t peakRssBytes() {
  rusage u{};
  if (getrusage(RUSAGE_SELF, &u) != 0) return 0;
  return std::size_t(u.ru_maxrss) * 1024;  // Linux reports kilobytes
}

std::size_t currentRssBytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::size_t(std::stoull(line.substr(6))) * 1024;
  return 0;
}

}  // namespace fa
