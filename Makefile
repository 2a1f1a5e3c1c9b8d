# FindAnything: the two entry points are `make demo` and `make test`.
# Both install missing Debian packages (scripts/install-deps.sh) and build
# in Release into build/.
BUILD_DIR ?= build
JOBS ?= $(shell nproc)
DEMO_OUT ?= out/demo

.PHONY: demo test deps build clean check-export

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

# The model export script against the C++ loaders (needs python3-torch; not part of CI).
check-export: build
	scripts/check-export.sh $(BUILD_DIR)

clean:
	rm -rf $(BUILD_DIR)
