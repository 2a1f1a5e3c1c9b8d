#pragma once
// Named, typed, documented tunables.
//
// Every config struct lists its fields once, in a visit() member:
//
//   struct SimConfig {
//     int width = 640;
//     template <class V> void visit(V&& v) { v("width", width, "px", "image width"); }
//   };
//
// A ConfigSchema binds such structs under a section name ("sim.width"), loads YAML files
// (section -> key -> value), applies `--set section.key=value` overrides and prints the
// effective configuration with units. Unknown keys and unparsable values are errors that
// name the file (or the override) and the key.
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace fa {

class ConfigSchema {
 public:
  struct Field {
    std::string key;   ///< "section.name"
    std::string type;  ///< "int", "double", "bool", "string", ...
    std::string unit;
    std::string help;
    std::function<std::string()> get;
    std::function<void(const std::string&)> set;  ///< throws std::invalid_argument
  };

  template <class T>
  void add(const std::string& key, T& value, const std::string& unit, const std::string& help);

  /// Binds every field of `cfg` (through cfg.visit) under `section.`.
  template <class C>
  void section(const std::string& name, C& cfg) {
    cfg.visit([&](const char* key, auto& value, const char* unit, const char* help) {
      add(name + "." + key, value, unit, help);
    });
  }

  /// Applies a YAML file: a map of sections, each a map of key: scalar.
  void loadYaml(const std::filesystem::path& file);
  /// Sets one field from text; `origin` names where the value came from, for errors.
  void set(const std::string& key, const std::string& value, const std::string& origin);
  /// Applies "section.key=value".
  void applyOverride(const std::string& assignment);

  bool has(const std::string& key) const { return find(key) != nullptr; }
  std::string get(const std::string& key) const;
  const std::vector<Field>& fields() const { return fields_; }
  /// The effective configuration as YAML, one commented line per field.
  std::string dump() const;

 private:
  const Field* find(const std::string& key) const;
  std::vector<Field> fields_;
};

namespace config_detail {
std::string toText(bool v);
std::string toText(int v);
std::string toText(unsigned v);
std::string toText(unsigned long v);
std::string toText(unsigned long long v);
std::string toText(long v);
std::string toText(double v);
std::string toText(float v);
std::string toText(const std::string& v);
void fromText(const std::string& s, bool& v);
void fromText(const std::string& s, int& v);
void fromText(const std::string& s, unsigned& v);
void fromText(const std::string& s, unsigned long& v);
void fromText(const std::string& s, unsigned long long& v);
void fromText(const std::string& s, long& v);
void fromText(const std::string& s, double& v);
void fromText(const std::string& s, float& v);
void fromText(const std::string& s, std::string& v);
template <class T> const char* typeName();
}  // namespace config_detail

template <class T>
void ConfigSchema::add(const std::string& key, T& value, const std::string& unit, const std::string& help) {
  Field f;
  f.key = key;
  f.type = config_detail::typeName<T>();
  f.unit = unit;
  f.help = help;
  f.get = [&value] { return config_detail::toText(value); };
  f.set = [&value](const std::string& s) { config_detail::fromText(s, value); };
  fields_.push_back(std::move(f));
}

}  // namespace fa
