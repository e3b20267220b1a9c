// onlinekf: saving and restoring the exact state of the predictors and the
// Kalman filter.
//
// Every predictor and SteadyStateKalmanFilter has serialize() / deserialize()
// (a string image) and save(path) / load(path) (a file).  The image is the
// container of detail/state_file.hpp: a magic number, the container version,
// the total length, the class name and its own payload version, named and
// typed records (little-endian, floats bit-exact) and a CRC-32.  Reading
// never trusts a length before checking it against the bytes that are there;
// a corrupted, truncated or foreign file raises StateFormatError (a
// std::invalid_argument), a file that cannot be read or written
// std::runtime_error.
#pragma once

#include <array>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>

#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {

/// Writes the file image `bytes` to `path`, replacing the file: the image
/// goes to `path + ".tmp"` first, which is then renamed over `path`, so a
/// crash in the middle of the write leaves the previous file intact (not
/// guarded against: power loss before the data reaches the disk).
/// I/O failures throw std::runtime_error naming the path and the reason.
inline void save_state_file(const std::string& path, std::string_view bytes) {
  const std::string tmp = path + ".tmp";
  errno = 0;
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) {
      const int err = errno;
      detail::throw_runtime_error("state file '" + path + "': cannot open '" + tmp + "' for writing" +
                                  (err ? ": " + std::generic_category().message(err) : std::string()));
    }
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) {
      const int err = errno;
      std::remove(tmp.c_str());
      detail::throw_runtime_error("state file '" + path + "': cannot write '" + tmp + "'" +
                                  (err ? ": " + std::generic_category().message(err) : std::string()));
    }
  }
#ifdef _WIN32
  std::remove(path.c_str());  // rename does not replace an existing file there
#endif
  errno = 0;
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    std::remove(tmp.c_str());
    detail::throw_runtime_error("state file '" + path + "': cannot rename '" + tmp + "' to it" +
                                (err ? ": " + std::generic_category().message(err) : std::string()));
  }
}

/// Reads the whole file at `path` (for StateReader).  Throws
/// std::runtime_error naming the path when it cannot be opened or read, and
/// StateFormatError when it is larger than max_bytes (read in chunks, so a
/// huge or endless file is not allocated whole).
inline std::string load_state_file(const std::string& path, std::uint64_t max_bytes = kStateDefaultMaxFileBytes) {
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    detail::throw_runtime_error("state file '" + path + "': cannot open for reading" +
                                (err ? ": " + std::generic_category().message(err) : std::string()));
  }
  std::string bytes;
  std::array<char, 1 << 16> chunk;
  errno = 0;
  while (in) {
    in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    const auto got = static_cast<std::size_t>(in.gcount());
    if (got > max_bytes - bytes.size())
      detail::throw_state_format_error("state file '" + path + "': larger than the limit of " +
                                       std::to_string(max_bytes) + " bytes");
    bytes.append(chunk.data(), got);
  }
  // A directory opens on some systems and then reads nothing with EISDIR.
  if (in.bad() || (bytes.empty() && errno != 0)) {
    const int err = errno;
    detail::throw_runtime_error("state file '" + path + "': read error" +
                                (err ? ": " + std::generic_category().message(err) : std::string()));
  }
  return bytes;
}

}  // namespace onlinekf
