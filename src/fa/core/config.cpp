#include "fa/core/config.hpp"

#include <charconv>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include "fa/core/error.hpp"

namespace fa {
namespace config_detail {

std::string toText(bool v) { return v ? "true" : "false"; }
std::string toText(int v) { return std::to_string(v); }
std::string toText(unsigned v) { return std::to_string(v); }
std::string toText(unsigned long v) { return std::to_string(v); }
std::string toText(unsigned long long v) { return std::to_string(v); }
std::string toText(long v) { return std::to_string(v); }
std::string toText(double v) { return fmt::format("{}", v); }
std::string toText(float v) { return fmt::format("{}", v); }
std::string toText(const std::string& v) { return v; }

namespace {
template <class T>
void parseNumber(const std::string& s, T& v) {
  T out{};
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, out);
  if (ec != std::errc() || ptr != end)
    throw std::invalid_argument(fmt::format("'{}' is not a valid {}", s, typeName<T>()));
  v = out;
}
}  // namespace

void fromText(const std::string& s, bool& v) {
  if (s == "true" || s == "1" || s == "yes" || s == "on") v = true;
  else if (s == "false" || s == "0" || s == "no" || s == "off") v = false;
  else throw std::invalid_argument(fmt::format("'{}' is not a boolean (true/false)", s));
}
void fromText(const std::string& s, int& v) { parseNumber(s, v); }
void fromText(const std::string& s, unsigned& v) { parseNumber(s, v); }
void fromText(const std::string& s, unsigned long& v) { parseNumber(s, v); }
void fromText(const std::string& s, unsigned long long& v) { parseNumber(s, v); }
void fromText(const std::string& s, long& v) { parseNumber(s, v); }
void fromText(const std::string& s, double& v) { parseNumber(s, v); }
void fromText(const std::string& s, float& v) { parseNumber(s, v); }
void fromText(const std::string& s, std::string& v) { v = s; }

template <> const char* typeName<bool>() { return "bool"; }
template <> const char* typeName<int>() { return "int"; }
template <> const char* typeName<unsigned>() { return "unsigned"; }
template <> const char* typeName<unsigned long>() { return "unsigned"; }
template <> const char* typeName<unsigned long long>() { return "unsigned"; }
template <> const char* typeName<long>() { return "int"; }
template <> const char* typeName<double>() { return "double"; }
template <> const char* typeName<float>() { return "float"; }
template <> const char* typeName<std::string>() { return "string"; }

}  // namespace config_detail

const ConfigSchema::Field* ConfigSchema::find(const std::string& key) const {
  for (const auto& f : fields_)
    if (f.key == key) return &f;
  return nullptr;
}

std::string ConfigSchema::get(const std::string& key) const {
  const Field* f = find(key);
  if (!f) throw std::invalid_argument("unknown configuration key '" + key + "'");
  return f->get();
}

void ConfigSchema::set(const std::string& key, const std::string& value, const std::string& origin) {
  const Field* f = find(key);
  if (!f) throw InputError(origin, "unknown configuration key '" + key + "'");
  try {
    f->set(value);
  } catch (const std::invalid_argument& e) {
    throw InputError(origin, fmt::format("{}: {}", key, e.what()));
  }
}

void ConfigSchema::applyOverride(const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError("--set " + assignment, "expected section.key=value");
  set(assignment.substr(0, eq), assignment.substr(eq + 1), "--set " + assignment);
}

void ConfigSchema::loadYaml(const std::filesystem::path& file) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(file.string());
  } catch (const YAML::BadFile&) {
    throw InputError(file, "cannot open configuration file");
  } catch (const YAML::Exception& e) {
    throw InputError(file, std::string("invalid YAML: ") + e.what());
  }
  if (root.IsNull()) return;
  if (!root.IsMap()) throw InputError(file, "expected a map of sections at the top level");
  for (const auto& section : root) {
    const auto name = section.first.as<std::string>();
    if (!section.second.IsMap())
      throw InputError(file, "section '" + name + "' must be a map of key: value");
    for (const auto& kv : section.second) {
      const auto key = name + "." + kv.first.as<std::string>();
      if (!kv.second.IsScalar()) throw InputError(file, "'" + key + "' must be a scalar");
      set(key, kv.second.Scalar(), file.string());
    }
  }
}

std::string ConfigSchema::dump() const {
  std::ostringstream out;
  std::string current;
  for (const auto& f : fields_) {
    const auto dot = f.key.find('.');
    const auto section = f.key.substr(0, dot);
    if (section != current) {
      out << section << ":\n";
      current = section;
    }
    std::string value = f.get();
    if (f.type == std::string("string")) value = "\"" + value + "\"";
    out << fmt::format("  {}: {:<12} # {}{}\n", f.key.substr(dot + 1), value,
                       f.unit.empty() ? "" : "[" + f.unit + "] ", f.help);
  }
  return out.str();
}

}  // namespace fa
