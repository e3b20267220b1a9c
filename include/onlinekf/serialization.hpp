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

/// The platform calls of save_state_file.  Each returns 0 or an errno-style
/// code (create_new and write_some through `err`), except replace, which
/// returns the reason of a failure as text ("" on success); text(err) is
/// the message of a code.
struct StateFileIo {
  static std::string text(int err) { return std::generic_category().message(err); }
#ifdef _WIN32
  static unsigned long long pid() { return static_cast<unsigned long long>(::_getpid()); }
  static int create_new(const std::string& name, int& err) {
    const int fd = ::_open(name.c_str(), _O_WRONLY | _O_CREAT | _O_EXCL | _O_BINARY, _S_IREAD | _S_IWRITE);
    err = fd < 0 ? errno : 0;
    return fd;
  }
  static long long write_some(int fd, const char* data, std::size_t n, int& err) {
    const int written = ::_write(fd, data, static_cast<unsigned>(std::min<std::size_t>(n, std::size_t(1) << 30)));
    err = written < 0 ? errno : 0;
    return written;
  }
  static int sync(int fd) { return ::_commit(fd) == 0 ? 0 : errno; }
  static int close_file(int fd) { return ::_close(fd) == 0 ? 0 : errno; }
  static void remove_file(const std::string& name) { ::_unlink(name.c_str()); }
  // One step that replaces the target (MOVEFILE_REPLACE_EXISTING) and
  // returns only once the move is on the disk (MOVEFILE_WRITE_THROUGH).
  static std::string replace(const std::string& from, const std::string& to) {
    if (::MoveFileExA(from.c_str(), to.c_str(), MOVEFILE_REPLACE_EXISTING | MOVEFILE_WRITE_THROUGH)) return {};
    return std::system_category().message(static_cast<int>(::GetLastError()));
  }
  // MOVEFILE_WRITE_THROUGH has flushed the directory entry already.
  template <typename Fail>
  static void sync_directory(const std::string&, const Fail&) {}
#else
  static unsigned long long pid() { return static_cast<unsigned long long>(::getpid()); }
  // 0666 before the umask, as for any file the user's program creates.
  static int create_new(const std::string& name, int& err) {
    const int fd = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    err = fd < 0 ? errno : 0;
    return fd;
  }
  static long long write_some(int fd, const char* data, std::size_t n, int& err) {
    const ::ssize_t written = ::write(fd, data, n);
    err = written < 0 ? errno : 0;
    return static_cast<long long>(written);
  }
  static int sync(int fd) {
#ifdef __APPLE__
    if (::fcntl(fd, F_FULLFSYNC) == 0) return 0;
#endif
    return ::fsync(fd) == 0 ? 0 : errno;
  }
  static int close_file(int fd) { return ::close(fd) == 0 ? 0 : errno; }
  static void remove_file(const std::string& name) { ::unlink(name.c_str()); }
  static std::string replace(const std::string& from, const std::string& to) {
    return ::rename(from.c_str(), to.c_str()) == 0 ? std::string() : text(errno);
  }
  // fsync of the directory; one that the file system does not support
  // (EINVAL, ENOTSUP) is skipped.
  template <typename Fail>
  static void sync_directory(const std::string& dir, const Fail& fail) {
    const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_CLOEXEC
#ifdef O_DIRECTORY
                                               | O_DIRECTORY
#endif
    );
    if (dir_fd < 0)
      fail("the new file is in place, but its directory '" + dir + "' cannot be opened to flush it", text(errno));
    const int dir_synced = ::fsync(dir_fd);
    const int dir_err = errno;
    ::close(dir_fd);
    if (dir_synced != 0 && dir_err != EINVAL && dir_err != ENOTSUP)
      fail("the new file is in place, but its directory '" + dir + "' cannot be flushed to the disk", text(dir_err));
  }
#endif
};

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
  using Io = detail::StateFileIo;
  const auto fail = [&](const std::string& what, const std::string& why) {
    detail::throw_runtime_error(detail::state_file_save_error(path, what, why));
  };
  int fd = -1;
  std::string tmp;
  for (unsigned attempt = 0; fd < 0; ++attempt) {
    tmp = detail::state_file_temporary_name(path, Io::pid(), attempt);
    int err = 0;
    fd = Io::create_new(tmp, err);
    if (fd < 0 && err == EINTR) continue;
    if (fd < 0 && (err != EEXIST || attempt >= 100))
      fail("cannot create the temporary file '" + tmp + "'", Io::text(err));
  }
  // From here on, every way out but success closes and removes tmp.
  struct Cleanup {
    int fd;
    const std::string& tmp;
    bool done = false;
    ~Cleanup() {
      if (done) return;
      if (fd >= 0) Io::close_file(fd);
      Io::remove_file(tmp);
    }
  } cleanup{fd, tmp};
  for (std::size_t done = 0; done < bytes.size();) {
    int err = 0;
    const long long n = Io::write_some(fd, bytes.data() + done, bytes.size() - done, err);
    if (n < 0 && err == EINTR) continue;
    if (n <= 0) fail("cannot write the temporary file '" + tmp + "'", Io::text(n < 0 ? err : ENOSPC));
    done += static_cast<std::size_t>(n);
  }
  // Flushed before the rename: otherwise a power loss can leave the renamed
  // file empty (the rename reaches the disk before the data).
  if (const int err = Io::sync(fd)) fail("cannot flush the temporary file '" + tmp + "' to the disk", Io::text(err));
  const int close_err = Io::close_file(fd);
  cleanup.fd = -1;
  if (close_err != 0 && close_err != EINTR) fail("cannot close the temporary file '" + tmp + "'", Io::text(close_err));
  if (const std::string why = Io::replace(tmp, path); !why.empty())
    fail("cannot replace it with the temporary file '" + tmp + "'", why);
  cleanup.done = true;
  // The rename is a change of the directory: flush it, so that it survives
  // a power loss.
  Io::sync_directory(detail::state_file_directory(path), fail);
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
