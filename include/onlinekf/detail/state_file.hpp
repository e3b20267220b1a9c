// onlinekf (internal): the versioned binary container behind every state
// file (serialization.hpp is the public header).
// IWYU pragma: private, include "onlinekf/serialization.hpp"
//
// A state file is a flat list of named, typed records inside a header and a
// checksum.  The classes that persist themselves choose the record names and
// their own payload version; this header only provides the container:
// StateWriter builds the file image, StateReader validates and reads it.
//
// Layout, byte by byte.  Every integer is little-endian whatever the host's
// byte order (written and read with shifts, never by copying an integer's
// memory); floating-point numbers are their IEEE-754 bit patterns, copied
// bit-exactly (so -0.0, denormals, infinities and NaN payloads survive and a
// restored state is bit-identical to the saved one).
//
//   offset   size  field
//   0        8     magic "ONLINEKF" (ASCII, no terminator)
//   8        4     container version, u32 (this header writes and reads 1)
//   12       8     total file length in bytes, u64, header and CRC included
//   20       1     kind length K, 1 ... 255
//   21       K     kind, e.g. "OnlinePredictor" (printable ASCII, no space)
//   21+K     4     payload version, u32 (the saving class's own format version)
//   25+K     4     record count, u32
//   29+K     ...   the records, one after the other:
//                    1      name length L, 1 ... 255
//                    L      name (printable ASCII, no space; unique in a file)
//                    1      type tag (StateType)
//                    then, by tag:
//                    u64, f64        8 bytes
//                    bool            1 byte, 0 or 1
//                    string          u64 byte count n, then n bytes
//                    f64/f32/u64     u64 rows, u64 cols, then rows * cols
//                    array           elements in column-major order, 8 or 4
//                                    bytes each
//   end-4    4     CRC-32 (IEEE 802.3 / zlib polynomial) of bytes [0, end-4)
//
// Why:
//   * the magic and the container version come first and are checked first,
//     so that any other file, or a file of a later container layout, gets a
//     clear message instead of a checksum failure;
//   * the total length tells a truncated file (a crash in the middle of a
//     write, a partial copy) from a corrupted one, with both byte counts in
//     the message;
//   * the CRC-32 detects every corruption of up to 32 consecutive bits, so
//     every single flipped byte, and all but ~2^-32 of random damage;
//   * the kind and payload version let each class refuse another class's file
//     and files written by a newer version of itself, and read older ones;
//   * type tags 2 and 4 (a signed 64-bit and a 32-bit float scalar) were
//     never written by any saving class and are no longer defined; a file
//     holding them is refused as an unknown type tag;
//   * the reader never trusts a length: every count (records, bytes, rows,
//     cols) is checked against the bytes actually left BEFORE anything is
//     allocated or read, with the products rows * cols * size checked for
//     overflow, so a corrupted or hostile file costs at most memory in
//     proportion to its own size, and fails with StateFormatError rather than
//     reading out of bounds.  The checks do not rely on the CRC: a file with
//     a recomputed, valid CRC goes through the same checks (the fuzz harness
//     tests/fuzz/fuzz_state_reader.cpp exercises exactly that).
#pragma once

#include <Eigen/Core>

#include <array>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

#include "onlinekf/error.hpp"

namespace onlinekf {

/// Thrown by StateReader (and load_state_file) for a file that is not a valid
/// state file of the expected kind: wrong magic, unsupported version, wrong
/// kind, truncation, checksum mismatch, malformed or duplicate records, a
/// missing record or one of another type or shape.  It is a
/// std::invalid_argument, so Python sees a ValueError.
class StateFormatError : public std::invalid_argument {
 public:
  /// Builds the error from its message (which starts with "state file").
  explicit StateFormatError(const std::string& what) : std::invalid_argument(what) {}
};

/// Type tag of a record in a state file (the byte after its name).
enum class StateType : std::uint8_t {
  U64 = 1,       ///< std::uint64_t
  F64 = 3,       ///< double (IEEE-754 binary64 bits)
  Bool = 5,      ///< bool, one byte 0 or 1
  String = 6,    ///< byte string with a u64 length
  F64Array = 7,  ///< rows x cols doubles, column-major
  F32Array = 8,  ///< rows x cols floats, column-major
  U64Array = 9   ///< rows x cols std::uint64_t, column-major
};

/// Name of a StateType as used in error messages ("u64", "f64 array", ...).
inline const char* to_string(StateType type) {
  switch (type) {
    case StateType::U64: return "u64";
    case StateType::F64: return "f64";
    case StateType::Bool: return "bool";
    case StateType::String: return "string";
    case StateType::F64Array: return "f64 array";
    case StateType::F32Array: return "f32 array";
    case StateType::U64Array: return "u64 array";
  }
  return "unknown";
}

/// The container version that StateWriter writes and StateReader reads.
inline constexpr std::uint32_t kStateContainerVersion = 1;

/// The 8 magic bytes at the start of every state file.
inline constexpr std::string_view kStateMagic{"ONLINEKF", 8};

/// Largest length of a kind or a record name, in bytes.
inline constexpr std::size_t kStateMaxNameLength = 255;

/// Default limit of load_state_file on the size of a file: 4 GiB.
inline constexpr std::uint64_t kStateDefaultMaxFileBytes = std::uint64_t(1) << 32;

namespace detail {

/// Throws StateFormatError(what).  Cold and out of line on purpose.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void throw_state_format_error(const std::string& what) {
  throw StateFormatError(what);
}

/// Throws std::runtime_error(what) (I/O failures).  Cold and out of line on purpose.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void throw_runtime_error(const std::string& what) {
  throw std::runtime_error(what);
}

/// The CRC-32 lookup table (reflected polynomial 0xEDB88320).
inline constexpr std::array<std::uint32_t, 256> make_crc32_table() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? (0xEDB88320u ^ (c >> 1)) : (c >> 1);
    table[i] = c;
  }
  return table;
}

/// CRC-32 as in IEEE 802.3, zlib and PNG: crc32("123456789") == 0xCBF43926.
inline std::uint32_t crc32(std::string_view bytes) {
  static constexpr std::array<std::uint32_t, 256> table = make_crc32_table();
  std::uint32_t c = 0xFFFFFFFFu;
  for (const char ch : bytes) c = table[(c ^ static_cast<unsigned char>(ch)) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

/// Whether text is a valid kind or record name: 1 ... 255 bytes of printable
/// ASCII other than space (0x21 ... 0x7E), so that it prints safely in messages.
inline bool is_state_name(std::string_view text) {
  if (text.empty() || text.size() > kStateMaxNameLength) return false;
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x21 || c > 0x7E) return false;
  }
  return true;
}

/// Appends the low `n` bytes of `value`, least significant first.
inline void put_le(std::string& out, std::uint64_t value, int n) {
  for (int i = 0; i < n; ++i) out.push_back(static_cast<char>(static_cast<unsigned char>((value >> (8 * i)) & 0xFFu)));
}

/// Reads `n` little-endian bytes at p (the caller has checked the bounds).
inline std::uint64_t get_le(const char* p, int n) {
  std::uint64_t value = 0;
  for (int i = 0; i < n; ++i) value |= std::uint64_t(static_cast<unsigned char>(p[i])) << (8 * i);
  return value;
}

/// The value of type To with the bytes of `from` (C++20's std::bit_cast):
/// the IEEE-754 bits of a double or float, or the number with given bits.
template <class To, class From>
To bit_cast(const From& from) {
  static_assert(sizeof(To) == sizeof(From), "bit_cast: the two types differ in size");
  To to;
  std::memcpy(&to, &from, sizeof to);
  return to;
}

static_assert(sizeof(double) == 8 && std::numeric_limits<double>::is_iec559, "state files need IEEE-754 double");
static_assert(sizeof(float) == 4 && std::numeric_limits<float>::is_iec559, "state files need IEEE-754 float");

/// The array StateType of an element type (double, float, std::uint64_t).
template <typename T>
struct state_array_type;
/// double arrays are F64Array.
template <>
struct state_array_type<double> {
  static constexpr StateType value = StateType::F64Array;  ///< the tag
};
/// float arrays are F32Array.
template <>
struct state_array_type<float> {
  static constexpr StateType value = StateType::F32Array;  ///< the tag
};
/// std::uint64_t arrays are U64Array.
template <>
struct state_array_type<std::uint64_t> {
  static constexpr StateType value = StateType::U64Array;  ///< the tag
};

/// Appends one array element's little-endian bytes.
inline void put_element(std::string& out, double x) { put_le(out, bit_cast<std::uint64_t>(x), 8); }
/// Appends one array element's little-endian bytes.
inline void put_element(std::string& out, float x) { put_le(out, bit_cast<std::uint32_t>(x), 4); }
/// Appends one array element's little-endian bytes.
inline void put_element(std::string& out, std::uint64_t x) { put_le(out, x, 8); }

/// Reads one array element of type T at p (bounds checked by the caller).
template <typename T>
T get_element(const char* p) {
  if constexpr (std::is_same_v<T, double>) {
    return bit_cast<double>(get_le(p, 8));
  } else if constexpr (std::is_same_v<T, float>) {
    return bit_cast<float>(static_cast<std::uint32_t>(get_le(p, 4)));
  } else {
    return get_le(p, 8);
  }
}

/// Fixed header bytes before the kind (magic, container version, length, K).
inline constexpr std::size_t kStatePrefixBytes = 8 + 4 + 8 + 1;
/// Smallest record: name length, a 1-byte name, the tag, a bool.
inline constexpr std::size_t kStateMinRecordBytes = 4;

}  // namespace detail

/// Builds a state file image: a kind, a payload version, then named records.
///
/// Names and the kind are 1 ... 255 bytes of printable ASCII without spaces;
/// a name may be used once per file.  Violations (and arrays with negative
/// dimensions or a null pointer to nonempty data) throw std::invalid_argument:
/// they are programming errors of the saving class, not file errors.
/// Arrays are stored in column-major order with their shape.
///
/// put(name, value) is overloaded on the exact value type (std::uint64_t,
/// double, bool, strings); a plain int is ambiguous on purpose: say which
/// width the file should hold.  A float scalar is stored as a double.
class StateWriter {
 public:
  /// A writer for a file of the given kind (e.g. "OnlinePredictor") and the
  /// saving class's payload format version.
  StateWriter(std::string_view kind, std::uint32_t payload_version)
      : kind_(kind), payload_version_(payload_version) {
    if (!detail::is_state_name(kind))
      detail::throw_invalid_argument("StateWriter: kind must be 1 to 255 printable ASCII characters without "
                                     "spaces, got '" + std::string(kind) + "'");
  }

  /// Adds a std::uint64_t record.
  StateWriter& put(std::string_view name, std::uint64_t value) {
    begin_record(name, StateType::U64);
    detail::put_le(body_, value, 8);
    return *this;
  }
  /// Adds a double record (its exact IEEE-754 bits).
  StateWriter& put(std::string_view name, double value) {
    begin_record(name, StateType::F64);
    detail::put_le(body_, detail::bit_cast<std::uint64_t>(value), 8);
    return *this;
  }
  /// Adds a bool record.
  StateWriter& put(std::string_view name, bool value) {
    begin_record(name, StateType::Bool);
    body_.push_back(value ? '\1' : '\0');
    return *this;
  }
  /// Adds a string record (any bytes, embedded zeros included).
  StateWriter& put(std::string_view name, std::string_view value) {
    begin_record(name, StateType::String);
    detail::put_le(body_, static_cast<std::uint64_t>(value.size()), 8);
    body_.append(value.data(), value.size());
    return *this;
  }
  /// Adds a string record (so that a string literal is not taken for a bool).
  StateWriter& put(std::string_view name, const char* value) {
    if (value == nullptr) detail::throw_invalid_argument("StateWriter: record '" + std::string(name) + "': null string");
    return put(name, std::string_view(value));
  }
  /// Adds a string record.
  StateWriter& put(std::string_view name, const std::string& value) { return put(name, std::string_view(value)); }

  /// Adds a rows x cols array of T (double, float or std::uint64_t) read in
  /// column-major order: element (i, j) is data[i + j * rows].  data may be
  /// null when rows * cols == 0.
  template <typename T>
  StateWriter& put_array(std::string_view name, const T* data, Eigen::Index rows, Eigen::Index cols) {
    constexpr StateType type = detail::state_array_type<T>::value;
    if (rows < 0 || cols < 0)
      detail::throw_invalid_argument("StateWriter: record '" + std::string(name) + "': negative shape " +
                                     detail::shape_string(rows, cols));
    if (data == nullptr && rows != 0 && cols != 0)
      detail::throw_invalid_argument("StateWriter: record '" + std::string(name) + "': null data for shape " +
                                     detail::shape_string(rows, cols));
    begin_record(name, type);
    detail::put_le(body_, static_cast<std::uint64_t>(rows), 8);
    detail::put_le(body_, static_cast<std::uint64_t>(cols), 8);
    if (rows != 0 && cols != 0) {
      const auto n = static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
      body_.reserve(body_.size() + n * sizeof(T));
      for (std::size_t k = 0; k < n; ++k) detail::put_element(body_, data[k]);
    }
    return *this;
  }

  /// Adds an Eigen matrix or vector (any storage order; a vector of size n
  /// is an n x 1 array, a row vector 1 x n), stored column-major with its shape.
  template <typename Derived>
  StateWriter& put_array(std::string_view name, const Eigen::MatrixBase<Derived>& value) {
    using T = typename Derived::Scalar;
    constexpr StateType type = detail::state_array_type<T>::value;
    const auto& m = value.eval();  // a reference for plain matrices; products etc. evaluated once
    const Eigen::Index rows = m.rows(), cols = m.cols();
    begin_record(name, type);
    detail::put_le(body_, static_cast<std::uint64_t>(rows), 8);
    detail::put_le(body_, static_cast<std::uint64_t>(cols), 8);
    if (rows == 0 || cols == 0) return *this;  // (no loop over the other, possibly huge, dimension)
    body_.reserve(body_.size() + static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols) * sizeof(T));
    for (Eigen::Index j = 0; j < cols; ++j)
      for (Eigen::Index i = 0; i < rows; ++i) detail::put_element(body_, static_cast<T>(m.coeff(i, j)));
    return *this;
  }

  /// The kind given to the constructor.
  const std::string& kind() const noexcept { return kind_; }
  /// The payload version given to the constructor.
  std::uint32_t payload_version() const noexcept { return payload_version_; }
  /// Number of records added so far.
  std::size_t record_count() const noexcept { return count_; }

  /// The whole file image: header, records, CRC-32.
  std::string bytes() const {
    std::string out;
    const std::size_t total = detail::kStatePrefixBytes + kind_.size() + 8 + body_.size() + 4;
    out.reserve(total);
    out.append(kStateMagic.data(), kStateMagic.size());
    detail::put_le(out, kStateContainerVersion, 4);
    detail::put_le(out, static_cast<std::uint64_t>(total), 8);
    detail::put_le(out, static_cast<std::uint64_t>(kind_.size()), 1);
    out += kind_;
    detail::put_le(out, payload_version_, 4);
    detail::put_le(out, static_cast<std::uint64_t>(count_), 4);
    out += body_;
    detail::put_le(out, detail::crc32(out), 4);
    return out;
  }

 private:
  void begin_record(std::string_view name, StateType type) {
    if (!detail::is_state_name(name))
      detail::throw_invalid_argument("StateWriter: record name must be 1 to 255 printable ASCII characters "
                                     "without spaces, got '" + std::string(name) + "'");
    if (count_ == std::numeric_limits<std::uint32_t>::max())
      detail::throw_invalid_argument("StateWriter: too many records (at most 2^32 - 1)");
    if (names_.find(name) != names_.end())
      detail::throw_invalid_argument("StateWriter: duplicate record name '" + std::string(name) + "'");
    names_.emplace(name);
    detail::put_le(body_, static_cast<std::uint64_t>(name.size()), 1);
    body_.append(name.data(), name.size());
    body_.push_back(static_cast<char>(static_cast<std::uint8_t>(type)));
    ++count_;
  }

  std::string kind_;
  std::uint32_t payload_version_;
  std::string body_;  // the records
  std::size_t count_ = 0;
  std::set<std::string, std::less<>> names_;
};

/// Validates a state file image and reads its records.
///
/// The constructor checks, in this order: the magic, the container version,
/// the declared length against the actual size, the CRC-32, the kind, the
/// payload version (at most max_payload_version), then every record (name,
/// type tag, lengths and shapes against the bytes left, duplicate names) and
/// that nothing follows the last record.  Nothing is allocated from a length
/// before that length has been checked against the bytes that hold it.
/// Every failure, there and in the accessors (missing record, other type or
/// shape), throws StateFormatError with a message that starts with
/// "state file" and names the field.
///
/// The reader keeps its own copy of the bytes; record values are decoded
/// when asked for.
class StateReader {
 public:
  /// Element matrix returned by get_array<T>.
  template <typename T>
  using Array = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>;

  /// Reads the file image `bytes`, which must be of kind `expected_kind` and
  /// have a payload version <= max_payload_version.
  StateReader(std::string bytes, std::string_view expected_kind, std::uint32_t max_payload_version)
      : bytes_(std::move(bytes)) {
    parse(expected_kind, max_payload_version);
  }
  /// Reads a copy of the file image `bytes` (see the other constructor).
  StateReader(std::string_view bytes, std::string_view expected_kind, std::uint32_t max_payload_version)
      : StateReader(std::string(bytes), expected_kind, max_payload_version) {}
  /// Deleted: a char pointer carries no length, and a file image contains
  /// zero bytes; pass a std::string or a std::string_view with its size.
  StateReader(const char* bytes, std::string_view expected_kind, std::uint32_t max_payload_version) = delete;

  /// The kind of the file (equal to the expected kind).
  const std::string& kind() const noexcept { return kind_; }
  /// The payload version of the file (<= the maximum given to the constructor).
  std::uint32_t payload_version() const noexcept { return payload_version_; }
  /// Number of records.
  std::size_t record_count() const noexcept { return records_.size(); }
  /// Names of the records in file order.
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    out.reserve(order_.size());
    for (const std::string* name : order_) out.push_back(*name);
    return out;
  }
  /// Whether a record of that name exists.
  bool has(std::string_view name) const { return records_.find(name) != records_.end(); }
  /// Type of the record `name` (StateFormatError if missing).
  StateType type(std::string_view name) const { return find(name).type; }
  /// Shape (rows, cols) of the array record `name` (StateFormatError if it is
  /// missing or not an array).
  std::pair<Eigen::Index, Eigen::Index> shape(std::string_view name) const {
    const Record& r = find(name);
    if (!is_array(r.type))
      detail::throw_state_format_error("state file: record '" + std::string(name) + "' has type " +
                                       to_string(r.type) + ", expected an array");
    return {static_cast<Eigen::Index>(r.rows), static_cast<Eigen::Index>(r.cols)};
  }

  /// The std::uint64_t record `name`.
  std::uint64_t get_u64(std::string_view name) const {
    return detail::get_le(data_of(name, StateType::U64), 8);
  }
  /// The double record `name`, bit-exact.
  double get_f64(std::string_view name) const {
    return detail::bit_cast<double>(detail::get_le(data_of(name, StateType::F64), 8));
  }
  /// The bool record `name`.
  bool get_bool(std::string_view name) const { return *data_of(name, StateType::Bool) != '\0'; }
  /// The string record `name`.
  std::string get_string(std::string_view name) const {
    const Record& r = find_typed(name, StateType::String);
    return bytes_.substr(r.offset, static_cast<std::size_t>(r.rows));
  }

  /// The array record `name` of element type T (double, float or
  /// std::uint64_t; no conversion between them).  expected_rows and
  /// expected_cols, when not negative, must equal its shape.
  template <typename T>
  Array<T> get_array(std::string_view name, Eigen::Index expected_rows = -1, Eigen::Index expected_cols = -1) const {
    const Record& r = find_typed(name, detail::state_array_type<T>::value);
    check_shape(name, r, expected_rows, expected_cols);
    Array<T> out(static_cast<Eigen::Index>(r.rows), static_cast<Eigen::Index>(r.cols));
    copy_elements(r, out.data());
    return out;
  }

 private:
  struct Record {
    StateType type;
    std::size_t offset;  // of the value (string bytes, array elements)
    std::uint64_t rows;  // string: byte count; arrays: rows
    std::uint64_t cols;  // arrays: cols
  };

  static bool is_array(StateType t) {
    return t == StateType::F64Array || t == StateType::F32Array || t == StateType::U64Array;
  }

  [[noreturn]] void fail(const std::string& what) const { detail::throw_state_format_error("state file: " + what); }

  const Record& find(std::string_view name) const {
    const auto it = records_.find(name);
    if (it == records_.end()) fail("missing record '" + printable(name) + "'");
    return it->second;
  }
  const Record& find_typed(std::string_view name, StateType type) const {
    const Record& r = find(name);
    if (r.type != type)
      fail("record '" + std::string(name) + "' has type " + to_string(r.type) + ", expected " + to_string(type));
    return r;
  }
  const char* data_of(std::string_view name, StateType type) const { return bytes_.data() + find_typed(name, type).offset; }

  void check_shape(std::string_view name, const Record& r, Eigen::Index rows, Eigen::Index cols) const {
    if ((rows >= 0 && r.rows != static_cast<std::uint64_t>(rows)) ||
        (cols >= 0 && r.cols != static_cast<std::uint64_t>(cols)))
      fail("record '" + std::string(name) + "' has shape " + std::to_string(r.rows) + "x" + std::to_string(r.cols) +
           ", expected " + (rows >= 0 ? std::to_string(rows) : std::string("any")) + "x" +
           (cols >= 0 ? std::to_string(cols) : std::string("any")));
  }

  template <typename T>
  void copy_elements(const Record& r, T* out) const {
    const std::size_t n = static_cast<std::size_t>(r.rows * r.cols);  // checked in parse()
    const char* p = bytes_.data() + r.offset;
    for (std::size_t k = 0; k < n; ++k) out[k] = detail::get_element<T>(p + k * sizeof(T));
  }

  // A name for messages: the text itself when it is a valid name, else a
  // placeholder (a looked-up name may be anything the caller passed).
  static std::string printable(std::string_view name) {
    return detail::is_state_name(name) ? std::string(name) : std::string("<invalid name>");
  }

  // Bytes left from pos to the start of the CRC.
  std::size_t left(std::size_t pos) const { return end_ - pos; }

  void need(std::size_t pos, std::uint64_t n, const std::string& where) const {
    if (n > left(pos))
      fail("truncated in " + where + " (needs " + std::to_string(n) + " bytes, " + std::to_string(left(pos)) +
           " left)");
  }

  void parse(std::string_view expected_kind, std::uint32_t max_payload_version) {
    const std::size_t size = bytes_.size();
    const char* b = bytes_.data();
    // Magic and container version: identify the file before anything else.
    const std::string_view head(b, size < kStateMagic.size() ? size : kStateMagic.size());
    if (head != kStateMagic.substr(0, head.size())) fail("not an onlinekf state file (bad magic bytes)");
    if (size < kStateMagic.size()) fail("truncated in the header (" + std::to_string(size) + " bytes)");
    if (size < 12) fail("truncated in the header (" + std::to_string(size) + " bytes)");
    const auto container = static_cast<std::uint32_t>(detail::get_le(b + 8, 4));
    if (container != kStateContainerVersion)
      fail("container version " + std::to_string(container) + " is not supported (this build reads version " +
           std::to_string(kStateContainerVersion) + ")");
    if (size < 20) fail("truncated in the header (" + std::to_string(size) + " bytes)");
    const std::uint64_t declared = detail::get_le(b + 12, 8);
    if (declared != size)
      fail(std::string(declared > size ? "truncated" : "has trailing bytes") + ": " + std::to_string(size) +
           " bytes, the header declares " + std::to_string(declared));
    constexpr std::size_t min_size = detail::kStatePrefixBytes + 1 + 8 + 4;  // 1-byte kind, no record
    if (size < min_size) fail("truncated in the header (" + std::to_string(size) + " bytes)");
    end_ = size - 4;
    const auto stored_crc = static_cast<std::uint32_t>(detail::get_le(b + end_, 4));
    const std::uint32_t crc = detail::crc32(std::string_view(b, end_));
    if (stored_crc != crc) fail("checksum mismatch: the file is corrupted");

    // Kind and payload version.
    std::size_t pos = 20;
    const std::size_t kind_length = static_cast<unsigned char>(b[pos++]);
    need(pos, kind_length, "the kind");
    kind_.assign(b + pos, kind_length);
    pos += kind_length;
    if (!detail::is_state_name(kind_)) fail("kind is not 1 to 255 printable ASCII characters without spaces");
    if (kind_ != expected_kind)
      fail("kind '" + kind_ + "', expected '" + printable(expected_kind) + "'");
    need(pos, 8, "the header");
    payload_version_ = static_cast<std::uint32_t>(detail::get_le(b + pos, 4));
    if (payload_version_ > max_payload_version)
      fail(kind_ + " payload version " + std::to_string(payload_version_) +
           " is newer than this build supports (at most " + std::to_string(max_payload_version) + ")");
    const std::uint64_t count = detail::get_le(b + pos + 4, 4);
    pos += 8;
    if (count > left(pos) / detail::kStateMinRecordBytes)
      fail("record count " + std::to_string(count) + " does not fit in the " + std::to_string(left(pos)) +
           " bytes left");
    order_.reserve(static_cast<std::size_t>(count));

    for (std::uint64_t i = 0; i < count; ++i) {
      const std::string where_index = "record " + std::to_string(i);
      need(pos, 1, where_index);
      const std::size_t name_length = static_cast<unsigned char>(b[pos++]);
      need(pos, name_length, "the name of " + where_index);
      const std::string_view name(b + pos, name_length);
      pos += name_length;
      if (!detail::is_state_name(name))
        fail(where_index + ": name is not 1 to 255 printable ASCII characters without spaces");
      const std::string where = "record '" + std::string(name) + "'";
      if (records_.find(name) != records_.end()) fail("duplicate " + where);
      need(pos, 1, where);
      const auto tag = static_cast<unsigned char>(b[pos++]);
      Record r{StateType::U64, 0, 0, 0};
      switch (tag) {
        case static_cast<unsigned char>(StateType::U64):
        case static_cast<unsigned char>(StateType::F64):
          r.type = static_cast<StateType>(tag);
          need(pos, 8, where);
          r.offset = pos;
          pos += 8;
          break;
        case static_cast<unsigned char>(StateType::Bool):
          r.type = StateType::Bool;
          need(pos, 1, where);
          if (b[pos] != '\0' && b[pos] != '\1')
            fail(where + ": bool byte is " + std::to_string(static_cast<unsigned char>(b[pos])) +
                 ", expected 0 or 1");
          r.offset = pos;
          pos += 1;
          break;
        case static_cast<unsigned char>(StateType::String): {
          r.type = StateType::String;
          need(pos, 8, where);
          r.rows = detail::get_le(b + pos, 8);
          pos += 8;
          need(pos, r.rows, where);
          r.offset = pos;
          pos += static_cast<std::size_t>(r.rows);
          break;
        }
        case static_cast<unsigned char>(StateType::F64Array):
        case static_cast<unsigned char>(StateType::F32Array):
        case static_cast<unsigned char>(StateType::U64Array): {
          r.type = static_cast<StateType>(tag);
          const std::uint64_t element = r.type == StateType::F32Array ? 4 : 8;
          need(pos, 16, where);
          r.rows = detail::get_le(b + pos, 8);
          r.cols = detail::get_le(b + pos + 8, 8);
          pos += 16;
          constexpr auto max_index = static_cast<std::uint64_t>(std::numeric_limits<Eigen::Index>::max());
          if (r.rows > max_index || r.cols > max_index)
            fail(where + ": shape " + std::to_string(r.rows) + "x" + std::to_string(r.cols) + " is too large");
          // rows * cols * element, refusing products that overflow 64 bits.
          constexpr std::uint64_t max_u64 = std::numeric_limits<std::uint64_t>::max();
          if (r.rows != 0 && r.cols != 0 && (r.rows > max_u64 / r.cols || r.rows * r.cols > max_u64 / element))
            fail(where + ": shape " + std::to_string(r.rows) + "x" + std::to_string(r.cols) +
                 " needs more than 2^64 bytes");
          const std::uint64_t n_bytes = r.rows * r.cols * element;
          need(pos, n_bytes, where);
          r.offset = pos;
          pos += static_cast<std::size_t>(n_bytes);
          break;
        }
        default:
          fail(where + ": unknown type tag " + std::to_string(tag));
      }
      const auto inserted = records_.emplace(std::string(name), r);
      order_.push_back(&inserted.first->first);
    }
    if (pos != end_)
      fail(std::to_string(end_ - pos) + " unexpected bytes after the last record");
  }

  std::string bytes_;
  std::size_t end_ = 0;  // offset of the CRC
  std::string kind_;
  std::uint32_t payload_version_ = 0;
  std::map<std::string, Record, std::less<>> records_;
  std::vector<const std::string*> order_;  // names in file order
};

namespace detail {

/// Reads the array record `name` of shape rows x cols and checks that every
/// entry is finite (StateFormatError otherwise).
template <typename Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> read_finite_array(const StateReader& r, const char* name,
                                                                        Eigen::Index rows, Eigen::Index cols) {
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> a = r.get_array<Scalar>(name, rows, cols);
  if (!a.allFinite()) throw_state_format_error(std::string("state file: record '") + name + "' has a non-finite entry");
  return a;
}

}  // namespace detail
}  // namespace onlinekf
