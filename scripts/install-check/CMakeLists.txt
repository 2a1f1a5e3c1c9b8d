# A project outside the tree that uses the installed library (scripts/check-install.sh).
cmake_minimum_required(VERSION 3.22)
project(fa_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(FindAnything REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE FindAnything::findanything)
