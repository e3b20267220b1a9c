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

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>

#ifdef _WIN32
#include <fcntl.h>
#include <io.h>
#include <process.h>
#include <sys/stat.h>
#ifndef NOMINMAX
#define NOMINMAX
#define ONLINEKF_UNDEF_NOMINMAX
#endif
#ifndef WIN32_LEAN_AND_MEAN
#define WIN32_LEAN_AND_MEAN
#define ONLINEKF_UNDEF_WIN32_LEAN_AND_MEAN
#endif
#include <windows.h>
#ifdef ONLINEKF_UNDEF_NOMINMAX
#undef NOMINMAX
#undef ONLINEKF_UNDEF_NOMINMAX
#endif
#ifdef ONLINEKF_UNDEF_WIN32_LEAN_AND_MEAN
#undef WIN32_LEAN_AND_MEAN
#undef ONLINEKF_UNDEF_WIN32_LEAN_AND_MEAN
#endif
#else
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>
#endif

#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {

namespace detail {

/// The directory part of `path` for fsync ("." when it has none).
inline std::string state_file_directory(const std::string& path) {
#ifdef _WIN32
  const std::size_t slash = path.find_last_of("/\\");
#else
  const std::size_t slash = path.find_last_of('/');
#endif
  if (slash == std::string::npos) return ".";
  if (slash == 0) return path.substr(0, 1);  // "/name"
  return path.substr(0, slash);
}

/// A name for the temporary file of one save, in the directory of `path`:
/// `path` + ".onlinekf-" + process id, a per-process counter and the clock,
/// in hex, + ".tmp".  Uniqueness does not rest on it: the file is created
/// with O_EXCL (CREATE_NEW) and another name is tried if it exists.
inline std::string state_file_temporary_name(const std::string& path, unsigned long long pid, unsigned attempt) {
  static std::atomic<unsigned long long> counter{0};
  const auto now = static_cast<unsigned long long>(std::chrono::steady_clock::now().time_since_epoch().count());
  char suffix[96];
  std::snprintf(suffix, sizeof suffix, ".onlinekf-%llx-%llx-%llx-%x.tmp", pid, counter.fetch_add(1), now, attempt);
  return path + suffix;
}

/// The message of an I/O failure of save_state_file.
inline std::string state_file_save_error(const std::string& path, const std::string& what, const std::string& why) {
  return "state file '" + path + "': " + what + (why.empty() ? std::string() : ": " + why);
}

}  // namespace detail

/// Writes the file image `bytes` to `path`, replacing the file atomically and
/// durably.
///
/// The image is written to a new temporary file in the directory of `path`
/// (a unique name, created exclusively, so concurrent saves to one path and
/// a file of the user's called `path + ".tmp"` never collide), flushed to the
/// disk (fsync; F_FULLFSYNC on macOS, _commit on Windows), then renamed over
/// `path` (POSIX rename; on Windows MoveFileExA with
/// MOVEFILE_REPLACE_EXISTING | MOVEFILE_WRITE_THROUGH, which replaces the
/// target in one step), and on POSIX the directory is flushed too, so that
/// the rename itself survives a power loss.  At every moment `path` is either
/// the complete old file or the complete new one: a crash (even SIGKILL or a
/// power loss) never leaves it empty or half-written.  Every error path
/// removes the temporary file; only a crash can leave one behind (named
/// `path` + ".onlinekf-<hex>.tmp").  A directory fsync that the file system
/// does not support (EINVAL, ENOTSUP) is skipped.  I/O failures throw
/// std::runtime_error naming the path and the reason, with the old file (if
/// any) unchanged, except a failed directory fsync, which is reported after
/// the new file is in place.
inline void save_state_file(const std::string& path, std::string_view bytes) {
#ifdef _WIN32
  const auto last_error_text = [] { return std::system_category().message(static_cast<int>(::GetLastError())); };
  const auto errno_text = [](int err) { return std::generic_category().message(err); };
  int fd = -1;
  std::string tmp;
  for (unsigned attempt = 0; fd < 0; ++attempt) {
    tmp = detail::state_file_temporary_name(path, static_cast<unsigned long long>(::_getpid()), attempt);
    fd = ::_open(tmp.c_str(), _O_WRONLY | _O_CREAT | _O_EXCL | _O_BINARY, _S_IREAD | _S_IWRITE);
    const int err = errno;
    if (fd < 0 && (err != EEXIST || attempt >= 100))
      detail::throw_runtime_error(detail::state_file_save_error(path, "cannot create the temporary file '" + tmp + "'",
                                                                errno_text(err)));
  }
  // From here on, every way out but success closes and removes tmp.
  struct Cleanup {
    int fd;
    const std::string& tmp;
    bool done = false;
    ~Cleanup() {
      if (done) return;
      if (fd >= 0) ::_close(fd);
      ::_unlink(tmp.c_str());
    }
  } cleanup{fd, tmp};
  const auto fail = [&](const std::string& what, const std::string& why) {
    detail::throw_runtime_error(detail::state_file_save_error(path, what, why));
  };
  for (std::size_t done = 0; done < bytes.size();) {
    const std::size_t chunk = std::min<std::size_t>(bytes.size() - done, std::size_t(1) << 30);
    const int n = ::_write(fd, bytes.data() + done, static_cast<unsigned>(chunk));
    if (n <= 0) fail("cannot write the temporary file '" + tmp + "'", errno_text(errno));
    done += static_cast<std::size_t>(n);
  }
  if (::_commit(fd) != 0) fail("cannot flush the temporary file '" + tmp + "' to the disk", errno_text(errno));
  const int closed = ::_close(fd);
  cleanup.fd = -1;
  if (closed != 0) fail("cannot close the temporary file '" + tmp + "'", errno_text(errno));
  if (!::MoveFileExA(tmp.c_str(), path.c_str(), MOVEFILE_REPLACE_EXISTING | MOVEFILE_WRITE_THROUGH))
    fail("cannot replace it with the temporary file '" + tmp + "'", last_error_text());
  cleanup.done = true;
#else
  const auto errno_text = [](int err) { return std::generic_category().message(err); };
  int fd = -1;
  std::string tmp;
  for (unsigned attempt = 0; fd < 0; ++attempt) {
    tmp = detail::state_file_temporary_name(path, static_cast<unsigned long long>(::getpid()), attempt);
    // 0666 before the umask, as for any file the user's program creates.
    fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    const int err = errno;
    if (fd < 0 && err == EINTR) continue;
    if (fd < 0 && (err != EEXIST || attempt >= 100))
      detail::throw_runtime_error(detail::state_file_save_error(path, "cannot create the temporary file '" + tmp + "'",
                                                                errno_text(err)));
  }
  // From here on, every way out but success closes and removes tmp.
  struct Cleanup {
    int fd;
    const std::string& tmp;
    bool done = false;
    ~Cleanup() {
      if (done) return;
      if (fd >= 0) ::close(fd);
      ::unlink(tmp.c_str());
    }
  } cleanup{fd, tmp};
  const auto fail = [&](const std::string& what, int err) {
    detail::throw_runtime_error(detail::state_file_save_error(path, what, errno_text(err)));
  };
  for (std::size_t done = 0; done < bytes.size();) {
    const ::ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) fail("cannot write the temporary file '" + tmp + "'", n < 0 ? errno : ENOSPC);
    done += static_cast<std::size_t>(n);
  }
  // fsync before the rename: otherwise a power loss can leave the renamed
  // file empty (the rename reaches the disk before the data).
#ifdef __APPLE__
  const bool synced = ::fcntl(fd, F_FULLFSYNC) == 0 || ::fsync(fd) == 0;
#else
  const bool synced = ::fsync(fd) == 0;
#endif
  if (!synced) fail("cannot flush the temporary file '" + tmp + "' to the disk", errno);
  const int closed = ::close(fd);
  cleanup.fd = -1;
  if (closed != 0 && errno != EINTR) fail("cannot close the temporary file '" + tmp + "'", errno);
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail("cannot replace it with the temporary file '" + tmp + "'", errno);
  cleanup.done = true;
  // The rename is a change of the directory: flush it, so that it survives
  // a power loss.
  const std::string dir = detail::state_file_directory(path);
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_CLOEXEC
#ifdef O_DIRECTORY
                                             | O_DIRECTORY
#endif
  );
  if (dir_fd < 0) fail("the new file is in place, but its directory '" + dir + "' cannot be opened to flush it", errno);
  const int dir_synced = ::fsync(dir_fd);
  const int dir_err = errno;
  ::close(dir_fd);
  if (dir_synced != 0 && dir_err != EINVAL && dir_err != ENOTSUP)
    fail("the new file is in place, but its directory '" + dir + "' cannot be flushed to the disk", dir_err);
#endif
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
