// fa: the FindAnything command-line tool. Thin: every subcommand calls into the library.
#include <cstdio>
#include <exception>

#include <spdlog/spdlog.h>

#include "app.hpp"
#include "fa/core/error.hpp"

namespace fa::app {

std::filesystem::path configDir() { return FA_CONFIG_DIR; }

void addConfigOptions(CLI::App* cmd, ConfigOptions& opts) {
  cmd->add_option("--config", opts.files, "YAML configuration file (repeatable, applied in order)")
      ->check(CLI::ExistingFile);
  // Every --set (and every flag that stands for one, addSetFlag) lands in one list in
  // command-line order, applied after the preset and the --config files.
  cmd->add_option_function<std::string>(
         "--set", [&opts](const std::string& v) { opts.overrides.push_back(v); }, "override one field: section.key=value (repeatable)")
      ->trigger_on_parse();
  cmd->add_flag("-q,--quiet", opts.quiet, "do not print the effective configuration");
}

void addSetFlag(CLI::App* cmd, ConfigOptions& opts, const std::string& name, const std::string& help, std::vector<std::string> sets) {
  cmd->add_flag_function(
         name,
         [&opts, sets](std::int64_t count) {
           if (count > 0) opts.overrides.insert(opts.overrides.end(), sets.begin(), sets.end());  // --flag=false: nothing
         },
         help + " (the same as --set " + sets.front() + (sets.size() > 1 ? " ..." : "") + ")")
      ->trigger_on_parse();
}

void addSetOption(CLI::App* cmd, ConfigOptions& opts, const std::string& name, const std::string& help, std::vector<std::string> keys) {
  cmd->add_option_function<std::string>(
         name,
         [&opts, keys](const std::string& v) {
           for (const auto& k : keys) opts.overrides.push_back(k + "=" + v);
         },
         help + " (the same as --set " + keys.front() + "=...)")
      ->trigger_on_parse();
}

void resolveConfig(Settings& s, const ConfigOptions& opts, const std::string& preset) {
  if (!preset.empty()) {
    const auto file = configDir() / (preset + ".yaml");
    if (std::filesystem::exists(file)) s.schema.loadYaml(file);
  }
  for (const auto& f : opts.files) s.schema.loadYaml(f);
  for (const auto& o : opts.overrides) s.schema.applyOverride(o);
}

void printConfig(const Settings& s, const ConfigOptions& opts) {
  if (!opts.quiet) std::fprintf(stderr, "# effective configuration\n%s", s.schema.dump().c_str());
}

}  // namespace fa::app

int main(int argc, char** argv) {
  spdlog::set_pattern("[%l] %v");
  CLI::App app{"FindAnything: open-vocabulary, object-centric occupancy mapping for robots"};
  app.require_subcommand(1);
  fa::app::Settings settings;
  fa::app::registerInfo(app, settings);
  fa::app::registerSim(app, settings);
  fa::app::registerDemo(app, settings);
  fa::app::registerBench(app, settings);
  fa::app::registerMap(app, settings);
  fa::app::registerQuery(app, settings);
  fa::app::registerEval(app, settings);
  fa::app::registerEvalTraj(app, settings);
  fa::app::registerSlam(app, settings);
  fa::app::registerExplore(app, settings);
  fa::app::registerServe(app, settings);
  fa::app::registerTokenize(app);
  fa::app::registerModels(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const fa::InputError& e) {
    std::fprintf(stderr, "fa: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fa: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
