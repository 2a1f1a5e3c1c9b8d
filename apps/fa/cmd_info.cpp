#include "app.hpp"
namespace fa::app {
void registerInfo(CLI::App& app, Settings& s) { app.add_subcommand("info", "describe a dataset folder (in progress)"); }
}  // namespace fa::app
