#pragma once
// Progress on stderr for long work: items done, rate and ETA; and the stopwatch that times
// the stages.
#include <chrono>
#include <cstddef>
#include <string>

namespace fa {

/// Milliseconds between laps (steady clock).
class Stopwatch {
 public:
  /// Milliseconds since the last lap (or construction).
  double lap() {
    const auto t = std::chrono::steady_clock::now();
    const double ms = std::chrono::duration<double, std::milli>(t - t0_).count();
    t0_ = t;
    return ms;
  }

 private:
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
};

/// Prints "[label] done/total unit, rate/s, ETA" at most every `interval_s` seconds
/// (more rarely when stderr is not a terminal). Not thread safe: call from one thread.
class Progress {
 public:
  Progress(std::string label, std::size_t total, std::string unit = "frames", double interval_s = 1.0);
  void update(std::size_t done);
  /// Prints a message on a line of its own (an event during the work), then the bar again.
  void note(const std::string& message);
  /// Prints the final line (total time and mean rate).
  void finish();

 private:
  void print(std::size_t done, bool final);
  std::string label_, unit_;
  std::size_t total_;
  double interval_s_;
  bool tty_;
  bool finished_ = false;
  std::size_t last_done_ = 0;
  std::chrono::steady_clock::time_point start_, last_print_;
};

/// Peak resident set size of this process, bytes (0 where unknown).
std::size_t peakRssBytes();
/// Current resident set size of this process, bytes (0 where unknown).
std::size_t currentRssBytes();

}  // namespace fa
