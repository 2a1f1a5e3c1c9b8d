cmake_minimum_required(VERSION 3.22)
project(FindAnything VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

option(FA_BUILD_TESTS "Build the tests" ON)
option(FA_BUILD_BENCHMARKS "Build the benchmarks" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs ximgproc features2d calib3d rgbd)
find_package(TBB REQUIRED)
find_package(embree 3 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(octomap REQUIRED)  # the integration benchmark's peer (Debian liboctomap-dev), linked by the bench library only
find_package(Torch REQUIRED)  # the clip backend's TorchScript models (Debian libtorch-dev 1.13)
find_package(ZLIB REQUIRED)  # gzip-compressed CLIP merges file (Debian zlib1g-dev)
find_package(Ceres REQUIRED)  # SLAM backend: pose-graph optimisation (Debian libceres-dev)
find_package(ompl REQUIRED)  # exploration paths: informed RRT* (Debian libompl-dev 1.5; variables, no imported target)
# OMPL_LIBRARIES also lists Boost's .so files (whose -dev packages OMPL does not pull in) and
# "ode": libompl.so alone is linked, it carries its own dependencies.
find_library(FA_OMPL_LIBRARY NAMES ompl PATHS ${OMPL_LIBRARY_DIRS} REQUIRED)
find_package(nanoflann REQUIRED)  # k-d tree of the semantic evaluation (Debian libnanoflann-dev, header-only)

# Root of the shared, read-only data (../shared/data from the project root).
include(GNUInstallDirs)
set(FA_SHARED_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Shared RGB-D data")

# The library: one folder per pipeline stage under src/fa/ (the benchmarks and their peers
# are a library of their own, below: the core does not link OctoMap).
file(GLOB FA_LIB_SOURCES CONFIGURE_DEPENDS
  src/fa/core/*.cpp src/fa/dataset/*.cpp src/fa/sim/*.cpp src/fa/map/*.cpp src/fa/eval/*.cpp
  src/fa/slam/*.cpp src/fa/submap/*.cpp src/fa/segments/*.cpp src/fa/features/*.cpp src/fa/query/*.cpp src/fa/pipeline/*.cpp
  src/fa/explore/*.cpp src/fa/viz/*.cpp src/fa/serve/*.cpp)
list(FILTER FA_LIB_SOURCES EXCLUDE REGEX "_test\\.cpp$")
# The Foxglove protocol's messages (src/fa/serve/foxglove_bridge.cpp): .proto files generated
# from npm's @foxglove/schemas (viewer/tools/foxglove-proto.mjs, after npm ci), compiled with
# Debian's protoc into the library.
find_package(Protobuf REQUIRED)  # libprotobuf-dev, protobuf-compiler
find_package(OpenSSL REQUIRED)  # the operator service's optional TLS (Beast's ssl_stream; Debian libssl-dev)
find_program(FA_NODE node)
find_program(FA_NPM npm)
set(FA_PROTO_DIR ${CMAKE_BINARY_DIR}/proto)
set(FA_FOXGLOVE_MESSAGES ArrowPrimitive Color CubePrimitive CylinderPrimitive FrameTransform FrameTransforms KeyValuePair
    LinePrimitive ModelPrimitive Point3 Pose Quaternion SceneEntity SceneEntityDeletion SceneUpdate SpherePrimitive TextPrimitive
    TriangleListPrimitive Vector3)
set(FA_VIEWER_STAMP ${CMAKE_SOURCE_DIR}/viewer/node_modules/.fa-npm-ci)
if(FA_NODE AND FA_NPM)
  add_custom_command(OUTPUT ${FA_VIEWER_STAMP}
    COMMAND ${FA_NPM} ci --no-audit --no-fund --loglevel=error
    COMMAND ${CMAKE_COMMAND} -E touch ${FA_VIEWER_STAMP}
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}/viewer
    DEPENDS ${CMAKE_SOURCE_DIR}/viewer/package-lock.json ${CMAKE_SOURCE_DIR}/viewer/package.json
    COMMENT "viewer: npm ci")
  set(FA_PROTOS "")
  set(FA_PROTO_SOURCES "")
  foreach(m ${FA_FOXGLOVE_MESSAGES})
    list(APPEND FA_PROTOS ${FA_PROTO_DIR}/foxglove/${m}.proto)
    list(APPEND FA_PROTO_SOURCES ${FA_PROTO_DIR}/foxglove/${m}.pb.cc)
  endforeach()
  add_custom_command(OUTPUT ${FA_PROTOS}
    COMMAND ${FA_NODE} ${CMAKE_SOURCE_DIR}/viewer/tools/foxglove-proto.mjs ${FA_PROTO_DIR}
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}/viewer
    DEPENDS ${FA_VIEWER_STAMP} ${CMAKE_SOURCE_DIR}/viewer/tools/foxglove-proto.mjs
    COMMENT "foxglove: .proto files from @foxglove/schemas")
  add_custom_command(OUTPUT ${FA_PROTO_SOURCES}
    COMMAND protobuf::protoc --cpp_out=${FA_PROTO_DIR} -I ${FA_PROTO_DIR} ${FA_PROTOS}
    DEPENDS ${FA_PROTOS}
    COMMENT "foxglove: protoc")
  list(APPEND FA_LIB_SOURCES ${FA_PROTO_SOURCES})
else()
  message(FATAL_ERROR "node and npm (Node.js 18 or 20) are needed: the viewer and the Foxglove protocol's schemas come from npm")
endif()
add_library(findanything ${FA_LIB_SOURCES})
if(FA_NODE AND FA_NPM)
  target_include_directories(findanything SYSTEM PRIVATE $<BUILD_INTERFACE:${FA_PROTO_DIR}>)
  target_link_libraries(findanything PRIVATE protobuf::libprotobuf)
endif()
add_library(FindAnything::findanything ALIAS findanything)
target_include_directories(findanything PUBLIC $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/src> $<INSTALL_INTERFACE:include>)
target_link_libraries(findanything PUBLIC
  Eigen3::Eigen ${OpenCV_LIBS} TBB::tbb embree yaml-cpp
  spdlog::spdlog fmt::fmt nlohmann_json::nlohmann_json ZLIB::ZLIB)
target_link_libraries(findanything PRIVATE nanoflann::nanoflann ${TORCH_LIBRARIES} Ceres::ceres ${FA_OMPL_LIBRARY} OpenSSL::SSL OpenSSL::Crypto)
# OMPL's config lists /usr/include among its include dirs (and its pkg-config adds -std=c++14):
# only its own folder is used.
target_include_directories(findanything SYSTEM PRIVATE ${OMPL_INCLUDE_DIR})
# Reported by the benchmarks (fa bench).
target_compile_definitions(findanything PRIVATE FA_BUILD_TYPE="${CMAKE_BUILD_TYPE}")

# The operator viewer (viewer/src, served by fa serve): its files and three.js, pinned by
# viewer/package-lock.json and installed with npm ci, into build/viewer.
set(FA_VIEWER_OUT ${CMAKE_BINARY_DIR}/viewer)
if(FA_NPM)
  file(GLOB FA_VIEWER_SOURCES CONFIGURE_DEPENDS viewer/src/*)
  set(FA_THREE ${CMAKE_SOURCE_DIR}/viewer/node_modules/three)
  add_custom_target(viewer ALL
    COMMAND ${CMAKE_COMMAND} -E make_directory ${FA_VIEWER_OUT}/vendor/addons/controls
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${FA_VIEWER_SOURCES} ${FA_VIEWER_OUT}/
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${FA_THREE}/build/three.module.js ${FA_VIEWER_OUT}/vendor/
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${FA_THREE}/examples/jsm/controls/OrbitControls.js ${FA_VIEWER_OUT}/vendor/addons/controls/
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_SOURCE_DIR}/viewer/node_modules/three-mesh-bvh/build/index.module.js ${FA_VIEWER_OUT}/vendor/three-mesh-bvh.module.js
    DEPENDS ${FA_VIEWER_STAMP} ${FA_VIEWER_SOURCES}
    COMMENT "viewer: files into ${FA_VIEWER_OUT}")
  install(DIRECTORY ${FA_VIEWER_OUT}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/findanything/viewer)
else()
  message(WARNING "npm not found: the viewer is not built (fa serve still answers its API)")
endif()

# Benchmarks, their peers (OctoMap) and the demo report and ablations: src/fa/bench/.
file(GLOB FA_BENCH_LIB_SOURCES CONFIGURE_DEPENDS src/fa/bench/*.cpp)
list(FILTER FA_BENCH_LIB_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(findanything_bench ${FA_BENCH_LIB_SOURCES})
target_link_libraries(findanything_bench PUBLIC findanything)
target_include_directories(findanything_bench PRIVATE ${OCTOMAP_INCLUDE_DIRS})
target_link_libraries(findanything_bench PRIVATE ${OCTOMAP_LIBRARIES} nanoflann::nanoflann)
target_compile_definitions(findanything_bench PRIVATE FA_BUILD_TYPE="${CMAKE_BUILD_TYPE}")

# The command-line tool.
file(GLOB FA_APP_SOURCES CONFIGURE_DEPENDS apps/fa/*.cpp)
add_executable(fa ${FA_APP_SOURCES})
target_link_libraries(fa PRIVATE findanything_bench findanything CLI11::CLI11)
target_compile_definitions(fa PRIVATE FA_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config" FA_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
  FA_VIEWER_BUILD_DIR="${CMAKE_BINARY_DIR}/viewer" FA_VIEWER_INSTALL_DIR="${CMAKE_INSTALL_FULL_DATADIR}/findanything/viewer")

if(FA_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB_RECURSE FA_TEST_SOURCES CONFIGURE_DEPENDS src/fa/*_test.cpp)
  # A sanitizer build may build only some test files (make check-sanitize's ThreadSanitizer
  # build: the tests that run threads).
  set(FA_TEST_FILTER "" CACHE STRING "regex of the test files to build (empty: all)")
  if(FA_TEST_FILTER)
    list(FILTER FA_TEST_SOURCES INCLUDE REGEX "${FA_TEST_FILTER}")
  endif()
  add_executable(fa_tests ${FA_TEST_SOURCES})
  target_link_libraries(fa_tests PRIVATE findanything_bench findanything GTest::gtest GTest::gtest_main OpenSSL::SSL OpenSSL::Crypto)
  target_compile_definitions(fa_tests PRIVATE
    FA_SHARED_DATA_DIR="${FA_SHARED_DATA_DIR}"
    FA_BINARY="$<TARGET_FILE:fa>")
  if(NOT FA_TEST_FILTER)
    add_dependencies(fa_tests fa)
  endif()
  gtest_discover_tests(fa_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  # The installed package works for a project outside the tree (find_package(FindAnything));
  # not in the sanitizer builds (the consumer is built without the sanitizers' runtimes).
  if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize")
    add_test(NAME InstallExport.FindPackageBuildsAConsumer COMMAND ${CMAKE_SOURCE_DIR}/scripts/check-install.sh ${CMAKE_BINARY_DIR})
  endif()
  # The operator service from outside (node:test, viewer/test/): the demo map built once by
  # a fixture (fa demo without ablations or mission, about 2 minutes), then the viewer in
  # headless Chromium (playwright-core) and a Foxglove protocol client (@foxglove/ws-protocol).
  if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize")
    set(FA_TEST_DEMO ${CMAKE_BINARY_DIR}/test-demo)
    add_test(NAME Viewer.DemoMapFixture COMMAND fa demo --out ${FA_TEST_DEMO} --no-ablations --explore-minutes 0 -q)
    set_tests_properties(Viewer.DemoMapFixture PROPERTIES FIXTURES_SETUP demo_map TIMEOUT 900)
    foreach(t BrowserQueryAndPick:viewer FoxgloveProtocolClient:foxglove MissionControl:mission)
      string(REPLACE ":" ";" parts ${t})
      list(GET parts 0 name)
      list(GET parts 1 file)
      add_test(NAME Viewer.${name} COMMAND ${FA_NODE} --test ${CMAKE_SOURCE_DIR}/viewer/test/${file}.test.mjs
               WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}/viewer)
      set_tests_properties(Viewer.${name} PROPERTIES TIMEOUT 300 FIXTURES_REQUIRED demo_map SKIP_REGULAR_EXPRESSION "# skipped 1"
                           ENVIRONMENT "FA_BIN=${CMAKE_BINARY_DIR}/fa;FA_TEST_MAP=${FA_TEST_DEMO}/map;FA_TEST_SCENE=${FA_TEST_DEMO}/scene")
    endforeach()
  endif()
endif()

if(FA_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  file(GLOB FA_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
  foreach(src ${FA_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE findanything_bench findanything benchmark::benchmark)
    target_compile_definitions(${name} PRIVATE FA_SHARED_DATA_DIR="${FA_SHARED_DATA_DIR}")
  endforeach()
endif()

# Installation with an exported package: another CMake project finds the library with
#   find_package(FindAnything REQUIRED)   target_link_libraries(app PRIVATE FindAnything::findanything)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS findanything EXPORT FindAnythingTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY src/fa DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.hpp"
        PATTERN "bench" EXCLUDE PATTERN "*_test*" EXCLUDE PATTERN "test_util.hpp" EXCLUDE)
install(EXPORT FindAnythingTargets NAMESPACE FindAnything:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/FindAnything)
configure_package_config_file(cmake/FindAnythingConfig.cmake.in ${CMAKE_BINARY_DIR}/FindAnythingConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/FindAnything)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/FindAnythingConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/FindAnythingConfig.cmake ${CMAKE_BINARY_DIR}/FindAnythingConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/FindAnything)
