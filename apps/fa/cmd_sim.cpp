#include "app.hpp"
namespace fa::app {
void registerSim(CLI::App& app, Settings& s) { app.add_subcommand("sim", "generate a synthetic indoor dataset (in progress)"); }
}  // namespace fa::app
