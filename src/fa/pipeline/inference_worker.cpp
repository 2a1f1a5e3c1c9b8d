#include "fa/pipeline/inference_worker.hpp"

#include <chrono>
#include <stdexcept>

namespace fa::pipeline {

InferenceWorker::InferenceWorker(IdSource& ids) : ids_(ids), thread_([this] { run(); }) {}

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

PendingFrame& InferenceWorker::take() {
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
  for (;;) {
    {
      std::unique_lock lock(mutex_);
      cv_.wait(lock, [this] { return stop_ || state_ == State::Running; });
      if (stop_) return;
    }
    try {
      ids_.infer(job_.job);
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
