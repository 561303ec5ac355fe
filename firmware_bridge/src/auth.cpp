#include "ecs_bridge/auth.hpp"

#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <sys/stat.h>

#include <cctype>
#include <fstream>
#include <sstream>

#include "ecs_bridge/config.hpp"

namespace ecs_bridge {

std::vector<uint8_t> ReadKeyFile(const std::string& path) {
  const std::string where = "bridge.auth_key_file '" + path + "'";
  if (path.empty()) {
    throw ConfigError("bridge.auth_key_file is required: the key that lets a client command the arm (on the twin the "
                      "launcher makes one per stack; on hardware `python -m ecs_runtime.auth PATH`)");
  }
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) throw ConfigError(where + ": file not found");
  if (!S_ISREG(info.st_mode)) throw ConfigError(where + ": not a regular file");
  if (info.st_mode & (S_IRWXG | S_IRWXO)) throw ConfigError(where + ": readable by others; chmod 600 it");
  if (info.st_size > 4096) throw ConfigError(where + ": too large for a key");
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  std::string hex;
  for (char ch : text.str()) {
    if (!std::isspace(static_cast<unsigned char>(ch))) hex.push_back(ch);
  }
  if (hex.size() % 2 != 0) throw ConfigError(where + ": not hex");
  std::vector<uint8_t> key;
  for (size_t i = 0; i < hex.size(); i += 2) {
    if (!std::isxdigit(static_cast<unsigned char>(hex[i])) || !std::isxdigit(static_cast<unsigned char>(hex[i + 1]))) {
      throw ConfigError(where + ": not hex");
    }
    key.push_back(static_cast<uint8_t>(std::stoi(hex.substr(i, 2), nullptr, 16)));
  }
  if (static_cast<int>(key.size()) < kMinKeyBytes) {
    throw ConfigError(where + ": " + std::to_string(key.size()) + " bytes, at least " + std::to_string(kMinKeyBytes) +
                      " needed");
  }
  return key;
}

std::vector<uint8_t> Hmac(const std::vector<uint8_t>& key, const uint8_t* data, size_t size) {
  std::vector<uint8_t> out(EVP_MAX_MD_SIZE);
  unsigned int len = 0;
  HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), data, size, out.data(), &len);
  out.resize(len);
  return out;
}

}  // namespace ecs_bridge
