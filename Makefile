# FindAnything: the two entry points are `make demo` and `make test`.
# Both install missing Debian packages (scripts/install-deps.sh) and build
# in Release into build/.
BUILD_DIR ?= build
JOBS ?= $(shell nproc)
DEMO_OUT ?= out/demo

.PHONY: demo test deps build clean check-export check-sanitize check-asan check-tsan bench-serve

demo: build
	./$(BUILD_DIR)/fa demo --out $(DEMO_OUT)

test: build
	ctest --test-dir $(BUILD_DIR) --output-on-failure -j$(JOBS)

deps:
	@scripts/install-deps.sh

build: deps
	@if [ ! -f $(BUILD_DIR)/build.ninja ]; then \
	  cmake -S . -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null; fi
	cmake --build $(BUILD_DIR) -j$(JOBS)

# The operator service under load (viewer/bench/serve-bench.mjs; needs make demo's scene):
# 8 clients on a live replay for BENCH_MINUTES, then a late joiner and the viewer on the
# demo building's SLAM map (built into out/bench-serve-slam-map on first use).
BENCH_MINUTES ?= 10
bench-serve: build
	node viewer/bench/serve-bench.mjs --minutes $(BENCH_MINUTES) --out out/bench-serve

# The model export script against the C++ loaders (needs python3-torch; not part of CI).
check-export: build
	scripts/check-export.sh $(BUILD_DIR)

# The sanitizers, each in its own build folder (run before finishing every issue):
#   build-asan: AddressSanitizer + UndefinedBehaviorSanitizer, the whole suite;
#   build-tsan: ThreadSanitizer, the tests that run threads (snapshots read while mapping,
#               the online schedule's network thread).
# Suppressions for uninstrumented libraries: scripts/sanitize/*.supp (each says why).
SAN_FLAGS = -fno-omit-frame-pointer -g -O1
TSAN_TESTS ?= Snapshots.*:OnlineMapping.*:Pipeline.OnlineMode*:Serve.*
check-sanitize: check-asan check-tsan

check-asan: deps
	@if [ ! -f build-asan/build.ninja ]; then cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=Debug -DFA_BUILD_BENCHMARKS=OFF \
	  -DCMAKE_CXX_FLAGS="$(SAN_FLAGS) -fsanitize=address,undefined -fno-sanitize-recover=undefined" >/dev/null; fi
	cmake --build build-asan -j$(JOBS)
	ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:suppressions=$(CURDIR)/scripts/sanitize/ubsan.supp \
	  ctest --test-dir build-asan --output-on-failure -j$(JOBS)

check-tsan: deps
	@if [ ! -f build-tsan/build.ninja ]; then cmake -S . -B build-tsan -G Ninja -DCMAKE_BUILD_TYPE=Debug -DFA_BUILD_BENCHMARKS=OFF \
	  -DFA_TEST_FILTER='semantic_mapper_test|map_builder_test|serve_test' -DCMAKE_CXX_FLAGS="$(SAN_FLAGS) -fsanitize=thread" >/dev/null; fi
	cmake --build build-tsan -j$(JOBS) --target fa_tests
	FA_TBB_SERIAL=1 TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1:suppressions=$(CURDIR)/scripts/sanitize/tsan.supp \
	  ./build-tsan/fa_tests --gtest_filter='$(TSAN_TESTS)'

clean:
	rm -rf $(BUILD_DIR)
