// Integrates one synthetic depth frame (a wall 2 m ahead) through the installed library and
// prints the map's block count: proof that find_package(FindAnything) gives a working library.
#include <cstdio>

#include <opencv2/core.hpp>

#include "fa/map/occupancy_map.hpp"

int main() {
  fa::PinholeCamera cam{64, 48, 50, 50, 31.5, 23.5};
  cv::Mat depth(cam.height, cam.width, CV_32FC1, cv::Scalar(2.0f));
  fa::map::OccupancyMap map;
  map.integrate(fa::map::IntegrationInput::registered(depth, nullptr, nullptr, cam, fa::Transform::Identity()));
  std::printf("blocks %zu\n", map.blockCount());
  return map.blockCount() > 0 ? 0 : 1;
}
