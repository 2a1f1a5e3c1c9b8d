#include "app.hpp"
namespace fa::app {
void registerDemo(CLI::App& app, Settings& s) { app.add_subcommand("demo", "run the main job on the embedded default scene (in progress)"); }
}  // namespace fa::app
