#include "fa/pipeline/inference_worker.hpp"

#include <chrono>
#include <stdexcept>

namespace fa::pipeline {

InferenceWorker::InferenceWorker(segments::Segmenter& segmenter, features::ImageEncoder& encoder)
    : segmenter_(segmenter), encoder_(encoder), thread_([this] { run(); }) {}

InferenceWorker::~InferenceWorker() {
  {
    std::unique_lock lock(mutex_);
    cv_.wait(lock, [this] { return state_ != State::Running; });
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

bool InferenceWorker::idle() const {
  std::lock_guard lock(mutex_);
  return state_ == State::Idle;
}

bool InferenceWorker::finished() const {
  std::lock_guard lock(mutex_);
  return state_ == State::Done;
}

void InferenceWorker::submit() {
  {
    std::lock_guard lock(mutex_);
    if (state_ != State::Idle) throw std::logic_error("InferenceWorker::submit while a job is in flight");
    state_ = State::Running;
  }
  cv_.notify_all();
}

InferenceWorker::Job& InferenceWorker::take() {
  std::unique_lock lock(mutex_);
  if (state_ == State::Idle) throw std::logic_error("InferenceWorker::take without a submitted job");
  cv_.wait(lock, [this] { return state_ == State::Done; });
  if (error_) {
    auto e = error_;
    error_ = nullptr;
    state_ = State::Idle;
    std::rethrow_exception(e);
  }
  return job_;
}

void InferenceWorker::release() {
  std::lock_guard lock(mutex_);
  state_ = State::Idle;
}

void InferenceWorker::run() {
  using Clock = std::chrono::steady_clock;
  for (;;) {
    {
      std::unique_lock lock(mutex_);
      cv_.wait(lock, [this] { return stop_ || state_ == State::Running; });
      if (stop_) return;
    }
    try {
      const dataset::FrameLabels* labels = job_.has_labels ? &job_.labels : nullptr;
      const auto t0 = Clock::now();
      segmenter_.segment({&job_.colour, &job_.depth, labels, job_.index}, job_.masks);
      const auto t1 = Clock::now();
      if (encoder_.dim() > 0) encoder_.encode({&job_.colour, &job_.depth, labels, job_.index}, job_.patches);
      const auto t2 = Clock::now();
      job_.segment_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
      job_.encode_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
    } catch (...) {
      std::lock_guard lock(mutex_);
      error_ = std::current_exception();
    }
    {
      std::lock_guard lock(mutex_);
      state_ = State::Done;
    }
    cv_.notify_all();
  }
}

}  // namespace fa::pipeline
