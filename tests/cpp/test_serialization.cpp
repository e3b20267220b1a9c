// Tests of the state file container (include/onlinekf/serialization.hpp):
// bit-exact round trips, the byte layout, and rejection of every truncation,
// every flipped byte, and crafted files whose CRC is valid but whose contents
// are not (wrong lengths, duplicate names, unknown tags, huge shapes).
#include <catch2/catch.hpp>

#include <onlinekf/serialization.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace {

using onlinekf::StateFormatError;
using onlinekf::StateReader;
using onlinekf::StateWriter;

using onlinekf::detail::bit_cast;
/// Bits of a double, to compare NaN payloads and signed zeros exactly.
inline std::uint64_t bits_of(double x) { return bit_cast<std::uint64_t>(x); }
/// Bits of a float.
inline std::uint32_t bits_of(float x) { return bit_cast<std::uint32_t>(x); }

/// Doubles whose bits a naive text or arithmetic round trip would change.
inline std::vector<double> special_doubles() {
  using L = std::numeric_limits<double>;
  return {0.0,
          -0.0,
          L::denorm_min(),
          -L::denorm_min(),
          L::min() / 3.0,  // a denormal
          L::min(),
          L::max(),
          -L::max(),
          L::infinity(),
          -L::infinity(),
          bit_cast<double>(0x7FF8000000001234ull),  // quiet NaN with a payload
          bit_cast<double>(0xFFF800000000ABCDull),  // negative quiet NaN with a payload
          bit_cast<double>(0x7FF0000000000001ull),  // signalling NaN
          0.1,
          -1.0 / 3.0};
}

/// Floats like special_doubles().
inline std::vector<float> special_floats() {
  using L = std::numeric_limits<float>;
  return {0.0f,        -0.0f,        L::denorm_min(), L::min() / 3.0f, L::max(), L::infinity(), -L::infinity(),
          bit_cast<float>(0x7FC01234u), bit_cast<float>(0xFFC0ABCDu), bit_cast<float>(0x7F800001u), 0.1f};
}

/// A file with one record of every type, including special values and empty arrays.
inline std::string sample_file() {
  StateWriter w("OnlinePredictor", 3);
  w.put("k", std::uint64_t(123456789012345ull));
  w.put("x", -0.0);
  w.put("flag", true);
  w.put("name", std::string("beta=2\0tail", 11));
  Eigen::MatrixXd P(3, 2);
  P << 1, 2, 3, 4, 5, 6;
  w.put_array("P", P);
  w.put_array("empty", Eigen::MatrixXd(0, 4));
  Eigen::VectorXf v(3);
  v << 1.0f, -2.0f, 0.25f;
  w.put_array("v", v);
  Eigen::Matrix<std::uint64_t, Eigen::Dynamic, Eigen::Dynamic> u(1, 2);
  u << 7, std::numeric_limits<std::uint64_t>::max();
  w.put_array("u", u);
  return w.bytes();
}

/// Little-endian u64 at offset `at` of s.
inline std::uint64_t read_u64(const std::string& s, std::size_t at) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= std::uint64_t(static_cast<unsigned char>(s[at + std::size_t(i)])) << (8 * i);
  return v;
}

/// Overwrites n little-endian bytes of s at `at` with value.
inline void write_le(std::string& s, std::size_t at, std::uint64_t value, int n) {
  for (int i = 0; i < n; ++i) s[at + std::size_t(i)] = static_cast<char>((value >> (8 * i)) & 0xFFu);
}

/// Makes the header's length and the CRC consistent with `body`, the file
/// without its CRC (so that a crafted change reaches the record parser).
inline std::string reseal(std::string body) {
  write_le(body, 12, body.size() + 4, 8);
  const std::uint32_t crc = onlinekf::detail::crc32(body);
  body.resize(body.size() + 4);
  write_le(body, body.size() - 4, crc, 4);
  return body;
}

/// Offset of the first byte after the (unique) occurrence of the record name
/// `name` with its length byte in front, i.e. the record's type tag.
inline std::size_t tag_offset(const std::string& file, const std::string& name) {
  const std::string key = std::string(1, static_cast<char>(name.size())) + name;
  const std::size_t at = file.find(key);
  REQUIRE(at != std::string::npos);
  REQUIRE(file.find(key, at + 1) == std::string::npos);
  return at + key.size();
}

/// The message of the StateFormatError that reading `file` throws ("" if none).
inline std::string error_of(const std::string& file, const std::string& kind = "OnlinePredictor",
                                std::uint32_t max_version = 3) {
  try {
    StateReader r(file, kind, max_version);
  } catch (const StateFormatError& e) {
    return e.what();
  }
  return "";
}

/// A temporary file name unique to this test process and `tag`.
inline std::string temp_path(const std::string& tag) {
  std::random_device rd;
  return (std::filesystem::temp_directory_path() /
          ("onlinekf_test_serialization_" + tag + "_" + std::to_string(rd()) + ".state"))
      .string();
}

}  // namespace

TEST_CASE("serialization: crc32 matches the standard check values", "[serialization]") {
  CHECK(onlinekf::detail::crc32("") == 0u);
  CHECK(onlinekf::detail::crc32("123456789") == 0xCBF43926u);
  CHECK(onlinekf::detail::crc32("The quick brown fox jumps over the lazy dog") == 0x414FA339u);
}

TEST_CASE("serialization: the byte layout of a one-record file is as documented", "[serialization]") {
  StateWriter w("K", 2);
  w.put("a", std::uint64_t(0x0102030405060708ull));
  const std::string b = w.bytes();
  std::string expected("ONLINEKF", 8);
  expected += std::string("\x01\x00\x00\x00", 4);                      // container version 1
  expected += std::string("\x2D\x00\x00\x00\x00\x00\x00\x00", 8);      // 45 bytes in all
  expected += std::string("\x01K", 2);                                 // kind
  expected += std::string("\x02\x00\x00\x00", 4);                      // payload version 2
  expected += std::string("\x01\x00\x00\x00", 4);                      // 1 record
  expected += std::string("\x01" "a" "\x01", 3);                       // name, tag u64
  expected += std::string("\x08\x07\x06\x05\x04\x03\x02\x01", 8);      // little-endian value
  REQUIRE(b.size() == 45);
  CHECK(b.substr(0, 41) == expected);
  const std::uint32_t crc = onlinekf::detail::crc32(std::string_view(b).substr(0, 41));
  CHECK(static_cast<unsigned char>(b[41]) == (crc & 0xFFu));
  CHECK(static_cast<unsigned char>(b[44]) == (crc >> 24));
  CHECK(w.record_count() == 1);
}

TEST_CASE("serialization: scalars round trip bit-exactly", "[serialization]") {
  const std::vector<double> doubles = special_doubles();
  StateWriter w("KalmanFilter", 1);
  for (std::size_t i = 0; i < doubles.size(); ++i) w.put("d" + std::to_string(i), doubles[i]);
  w.put("u0", std::uint64_t(0));
  w.put("umax", std::numeric_limits<std::uint64_t>::max());
  w.put("t", true);
  w.put("false", false);
  w.put("literal", "a string literal");
  w.put("empty_string", std::string());
  w.put("binary", std::string("\0\xff\n\x80", 4));

  const StateReader r(w.bytes(), "KalmanFilter", 1);
  for (std::size_t i = 0; i < doubles.size(); ++i) {
    INFO("double " << i);
    CHECK(bits_of(r.get_f64("d" + std::to_string(i))) == bits_of(doubles[i]));
  }
  CHECK(r.get_u64("u0") == 0u);
  CHECK(r.get_u64("umax") == std::numeric_limits<std::uint64_t>::max());
  CHECK(r.get_bool("t"));
  CHECK_FALSE(r.get_bool("false"));
  CHECK(r.type("literal") == onlinekf::StateType::String);  // not taken for a bool
  CHECK(r.get_string("literal") == "a string literal");
  CHECK(r.get_string("empty_string").empty());
  CHECK(r.get_string("binary") == std::string("\0\xff\n\x80", 4));
  CHECK(r.kind() == "KalmanFilter");
  CHECK(r.payload_version() == 1u);
  CHECK(r.record_count() == doubles.size() + 7);
}

TEST_CASE("serialization: arrays round trip bit-exactly with their shape", "[serialization]") {
  const std::vector<double> doubles = special_doubles();
  const std::vector<float> floats = special_floats();
  Eigen::MatrixXd D(3, 5);
  for (Eigen::Index k = 0; k < D.size(); ++k) D(k) = doubles[std::size_t(k) % doubles.size()];
  Eigen::MatrixXf F(static_cast<Eigen::Index>(floats.size()), 1);
  for (Eigen::Index k = 0; k < F.size(); ++k) F(k) = floats[std::size_t(k)];
  Eigen::Matrix<std::uint64_t, Eigen::Dynamic, Eigen::Dynamic> U(2, 2);
  U << 0, 1, std::uint64_t(1) << 63, std::numeric_limits<std::uint64_t>::max();

  StateWriter w("OnlinePredictor", 1);
  w.put_array("D", D).put_array("F", F).put_array("U", U);
  w.put_array("e0x4", Eigen::MatrixXd(0, 4));
  w.put_array("e4x0", Eigen::MatrixXf(4, 0));
  w.put_array("e0x0", Eigen::Matrix<std::uint64_t, Eigen::Dynamic, Eigen::Dynamic>(0, 0));
  w.put_array("vec", Eigen::VectorXd::LinSpaced(4, 1.0, 4.0));
  w.put_array("row", Eigen::RowVectorXd::LinSpaced(3, 1.0, 3.0));

  const StateReader r(w.bytes(), "OnlinePredictor", 1);
  const Eigen::MatrixXd D2 = r.get_array<double>("D", 3, 5);
  REQUIRE(D2.rows() == 3);
  REQUIRE(D2.cols() == 5);
  for (Eigen::Index k = 0; k < D.size(); ++k) CHECK(bits_of(D2(k)) == bits_of(D(k)));
  const Eigen::MatrixXf F2 = r.get_array<float>("F");
  REQUIRE(F2.rows() == F.rows());
  REQUIRE(F2.cols() == 1);
  for (Eigen::Index k = 0; k < F.size(); ++k) CHECK(bits_of(F2(k)) == bits_of(F(k)));
  CHECK(r.get_array<std::uint64_t>("U") == U);

  const Eigen::MatrixXd e0x4 = r.get_array<double>("e0x4", 0, 4);
  CHECK(e0x4.rows() == 0);
  CHECK(e0x4.cols() == 4);
  const Eigen::MatrixXf e4x0 = r.get_array<float>("e4x0");
  CHECK(e4x0.rows() == 4);
  CHECK(e4x0.cols() == 0);
  CHECK(r.get_array<std::uint64_t>("e0x0").size() == 0);
  CHECK(r.shape("e0x4") == std::make_pair(Eigen::Index(0), Eigen::Index(4)));

  CHECK(r.get_array<double>("vec", 4, 1) == Eigen::VectorXd::LinSpaced(4, 1.0, 4.0));
  CHECK(r.shape("row") == std::make_pair(Eigen::Index(1), Eigen::Index(3)));
  CHECK_THROWS_AS(r.get_array<double>("row", -1, 1), StateFormatError);
}

TEST_CASE("serialization: arrays are stored column-major whatever the input layout", "[serialization]") {
  const double raw[6] = {1, 2, 3, 4, 5, 6};  // 2 x 3, column-major
  Eigen::Matrix<double, 2, 3, Eigen::RowMajor> row_major;
  row_major << 1, 3, 5, 2, 4, 6;  // the same matrix
  StateWriter w("OnlinePredictor", 1);
  w.put_array("raw", raw, 2, 3);
  w.put_array("row_major", row_major);
  w.put_array("expression", row_major.transpose() * 2.0);
  w.put_array("null_empty", static_cast<const float*>(nullptr), 0, 7);
  const std::string b = w.bytes();
  const StateReader r(b, "OnlinePredictor", 1);
  Eigen::MatrixXd expected(2, 3);
  expected << 1, 3, 5, 2, 4, 6;
  CHECK(r.get_array<double>("raw") == expected);
  CHECK(r.get_array<double>("row_major") == expected);
  CHECK(r.get_array<double>("expression") == (2.0 * expected.transpose()).eval());
  CHECK(r.shape("null_empty") == std::make_pair(Eigen::Index(0), Eigen::Index(7)));
  // In the file, "raw" is followed by its shape and the elements 1, 2, ..., 6 in order.
  const std::size_t at = tag_offset(b, "raw") + 1;
  CHECK(read_u64(b, at) == 2u);
  CHECK(read_u64(b, at + 8) == 3u);
  for (int k = 0; k < 6; ++k) CHECK(read_u64(b, at + 16 + 8 * std::size_t(k)) == bits_of(double(k + 1)));
}

TEST_CASE("serialization: names lists the records in file order", "[serialization]") {
  const StateReader r(sample_file(), "OnlinePredictor", 3);
  CHECK(r.names() == std::vector<std::string>{"k", "x", "flag", "name", "P", "empty", "v", "u"});
  CHECK(r.has("P"));
  CHECK_FALSE(r.has("Q"));
  CHECK_FALSE(r.has(""));
}

TEST_CASE("serialization: every truncation of a valid file is rejected", "[serialization]") {
  const std::string file = sample_file();
  REQUIRE(error_of(file).empty());
  for (std::size_t n = 0; n < file.size(); ++n) {
    INFO("truncated to " << n << " of " << file.size() << " bytes");
    CHECK_THROWS_AS(StateReader(file.substr(0, n), "OnlinePredictor", 3), StateFormatError);
  }
  CHECK(error_of(file.substr(0, file.size() - 1)) ==
        "state file: truncated: " + std::to_string(file.size() - 1) + " bytes, the header declares " +
            std::to_string(file.size()));
}

TEST_CASE("serialization: truncated records are rejected even with a valid length and CRC", "[serialization]") {
  // The record parser's own bounds checks, without help from the header
  // length or the CRC: every prefix of the records, resealed.
  const std::string file = sample_file();
  const std::size_t records_start = 21 + std::string("OnlinePredictor").size() + 8;
  for (std::size_t n = records_start; n < file.size() - 4; ++n) {
    INFO("records cut after " << n << " bytes");
    CHECK_THROWS_AS(StateReader(reseal(file.substr(0, n)), "OnlinePredictor", 3), StateFormatError);
  }
  // The message names the record and both byte counts.
  const std::size_t p_data = tag_offset(file, "P") + 1 + 16;
  CHECK(error_of(reseal(file.substr(0, p_data + 40))) ==
        "state file: truncated in record 'P' (needs 48 bytes, 40 left)");
}

TEST_CASE("serialization: every flipped bit and byte of a valid file is rejected", "[serialization]") {
  const std::string file = sample_file();
  for (std::size_t at = 0; at < file.size(); ++at) {
    for (int bit = 0; bit < 8; ++bit) {
      std::string bad = file;
      bad[at] = static_cast<char>(bad[at] ^ (1 << bit));
      INFO("bit " << bit << " of byte " << at);
      CHECK_THROWS_AS(StateReader(bad, "OnlinePredictor", 3), StateFormatError);
    }
    std::string bad = file;
    bad[at] = static_cast<char>(~bad[at]);
    INFO("byte " << at << " inverted");
    CHECK_THROWS_AS(StateReader(bad, "OnlinePredictor", 3), StateFormatError);
  }
  // A flip in the records (past the header) is a checksum failure.
  std::string bad = file;
  bad[file.size() - 10] ^= 0x01;
  CHECK(error_of(bad) == "state file: checksum mismatch: the file is corrupted");
}

TEST_CASE("serialization: wrong magic, container version, kind and payload version", "[serialization]") {
  const std::string file = sample_file();
  CHECK(error_of("") == "state file: truncated in the header (0 bytes)");
  CHECK(error_of("ONLI") == "state file: truncated in the header (4 bytes)");
  CHECK(error_of("PK\x03\x04 not a state file") == "state file: not an onlinekf state file (bad magic bytes)");
  std::string v2 = file;
  v2[8] = 2;
  CHECK(error_of(v2) == "state file: container version 2 is not supported (this build reads version 1)");
  CHECK(error_of(file, "KalmanFilter") == "state file: kind 'OnlinePredictor', expected 'KalmanFilter'");
  CHECK(error_of(file, "OnlinePredictor", 2) ==
        "state file: OnlinePredictor payload version 3 is newer than this build supports (at most 2)");
  // Older payload versions are accepted and reported.
  const StateReader r(file, "OnlinePredictor", 7);
  CHECK(r.payload_version() == 3u);
  CHECK(error_of(file + "x") == "state file: has trailing bytes: " + std::to_string(file.size() + 1) +
                                        " bytes, the header declares " + std::to_string(file.size()));
}

TEST_CASE("serialization: duplicate names are refused by the writer and the reader", "[serialization]") {
  StateWriter w("OnlinePredictor", 1);
  w.put("a", 1.0);
  CHECK_THROWS_WITH(w.put("a", 2.0), Catch::Contains("duplicate record name 'a'"));
  CHECK_THROWS_AS(w.put_array("a", Eigen::MatrixXd::Zero(1, 1)), std::invalid_argument);
  w.put("b", 3.0);
  // Rename record "b" to "a" in the image and reseal it.
  std::string body = w.bytes();
  body.resize(body.size() - 4);
  const std::size_t b_name = tag_offset(body, "b") - 1;
  body[b_name] = 'a';
  CHECK(error_of(reseal(body), "OnlinePredictor", 1) == "state file: duplicate record 'a'");
}

TEST_CASE("serialization: unknown type tags, bad bools, bad names and extra bytes are rejected", "[serialization]") {
  StateWriter w("OnlinePredictor", 1);
  w.put("flag", true);
  std::string body = w.bytes();
  body.resize(body.size() - 4);
  const std::size_t tag = tag_offset(body, "flag");
  // 2 and 4 were a signed 64-bit and a float scalar, never written by any
  // saving class and no longer defined.
  for (const int t : {0, 2, 4, 10, 200, 255}) {
    std::string bad = body;
    bad[tag] = static_cast<char>(t);
    CHECK(error_of(reseal(bad), "OnlinePredictor", 1) ==
          "state file: record 'flag': unknown type tag " + std::to_string(t));
  }
  std::string two = body;
  two[tag + 1] = 2;
  CHECK(error_of(reseal(two), "OnlinePredictor", 1) ==
        "state file: record 'flag': bool byte is 2, expected 0 or 1");
  std::string space = body;
  space[tag - 2] = ' ';  // "flag" -> "fl g"
  CHECK(error_of(reseal(space), "OnlinePredictor", 1) ==
        "state file: record 0: name is not 1 to 255 printable ASCII characters without spaces");
  std::string empty_name = body;
  empty_name[tag - 5] = 0;  // name length 0
  CHECK_THROWS_AS(StateReader(reseal(empty_name), "OnlinePredictor", 1), StateFormatError);
  CHECK(error_of(reseal(body + "xyz"), "OnlinePredictor", 1) ==
        "state file: 3 unexpected bytes after the last record");
}

TEST_CASE("serialization: huge declared lengths are rejected before allocating", "[serialization]") {
  // Each crafted file is small and has a valid CRC, and the record under
  // test is the last one with its data cut off: a reader that trusted the
  // length would allocate (std::bad_alloc, std::length_error) or read past
  // the end, and one that let rows * cols * 8 wrap around to 0 would accept
  // the file, instead of throwing StateFormatError.
  StateWriter w("OnlinePredictor", 1);
  w.put("s", std::string("abcd"));
  w.put_array("A", Eigen::MatrixXd::Ones(2, 2));
  std::string body = w.bytes();
  body.resize(body.size() - 4);
  const std::size_t a_shape = tag_offset(body, "A") + 1;
  const std::string no_data = body.substr(0, a_shape + 16);
  const std::uint64_t two32 = std::uint64_t(1) << 32;
  const std::uint64_t all = ~std::uint64_t(0);
  struct Case {
    std::uint64_t rows, cols;
    std::string message;
  };
  const Case cases[] = {
      {two32, two32, "state file: record 'A': shape 4294967296x4294967296 needs more than 2^64 bytes"},
      {std::uint64_t(1) << 61, 1, "state file: record 'A': shape 2305843009213693952x1 needs more than 2^64 bytes"},
      {std::uint64_t(1) << 40, 1, "state file: truncated in record 'A' (needs 8796093022208 bytes, 0 left)"},
      {all, all, "state file: record 'A': shape 18446744073709551615x18446744073709551615 is too large"},
      {all, 0, "state file: record 'A': shape 18446744073709551615x0 is too large"},
      {1, 1, "state file: truncated in record 'A' (needs 8 bytes, 0 left)"}};
  for (const Case& c : cases) {
    std::string bad = no_data;
    write_le(bad, a_shape, c.rows, 8);
    write_le(bad, a_shape + 8, c.cols, 8);
    INFO("shape " << c.rows << " x " << c.cols);
    CHECK(error_of(reseal(bad), "OnlinePredictor", 1) == c.message);
  }
  std::string more = body;  // 3 x 2 with the 2 x 2 data present
  write_le(more, a_shape, 3, 8);
  CHECK(error_of(reseal(more), "OnlinePredictor", 1) ==
        "state file: truncated in record 'A' (needs 48 bytes, 32 left)");

  // The same for a string's length.
  StateWriter ws("OnlinePredictor", 1);
  ws.put("s", std::string("abcd"));
  std::string s_body = ws.bytes();
  s_body.resize(s_body.size() - 4);
  const std::size_t s_length = tag_offset(s_body, "s") + 1;
  const std::string s_no_data = s_body.substr(0, s_length + 8);
  for (const std::uint64_t length : {std::uint64_t(1) << 40, all}) {
    std::string bad = s_no_data;
    write_le(bad, s_length, length, 8);
    CHECK(error_of(reseal(bad), "OnlinePredictor", 1) ==
          "state file: truncated in record 's' (needs " + std::to_string(length) + " bytes, 0 left)");
  }
  std::string five = s_body;
  write_le(five, s_length, 5, 8);
  CHECK(error_of(reseal(five), "OnlinePredictor", 1) ==
        "state file: truncated in record 's' (needs 5 bytes, 4 left)");

  // A record count that the bytes cannot hold is refused before reserving.
  std::string count = body;
  write_le(count, 21 + 15 + 4, 0xFFFFFFFFu, 4);
  CHECK_THROWS_WITH(StateReader(reseal(count), "OnlinePredictor", 1),
                    Catch::StartsWith("state file: record count 4294967295 does not fit"));

  // An empty array may have a large (representable) other dimension: it
  // holds no element, and reading it allocates nothing.
  std::string wide = no_data;
  write_le(wide, a_shape, 0, 8);
  write_le(wide, a_shape + 8, std::uint64_t(1) << 62, 8);
  const StateReader r(reseal(wide), "OnlinePredictor", 1);
  CHECK(r.shape("A") == std::make_pair(Eigen::Index(0), (Eigen::Index(1) << 62)));
  CHECK(r.get_array<double>("A").cols() == (Eigen::Index(1) << 62));
  CHECK(r.get_string("s") == "abcd");
}

TEST_CASE("serialization: accessors reject missing records, other types and shapes", "[serialization]") {
  const StateReader r(sample_file(), "OnlinePredictor", 3);
  CHECK_THROWS_WITH(r.get_f64("nope"), "state file: missing record 'nope'");
  CHECK_THROWS_WITH(r.get_f64("k"), "state file: record 'k' has type u64, expected f64");
  CHECK_THROWS_WITH(r.get_u64("x"), "state file: record 'x' has type f64, expected u64");
  CHECK_THROWS_WITH(r.get_bool("name"), "state file: record 'name' has type string, expected bool");
  CHECK_THROWS_WITH(r.get_string("flag"), "state file: record 'flag' has type bool, expected string");
  CHECK_THROWS_WITH(r.get_array<float>("P"), "state file: record 'P' has type f64 array, expected f32 array");
  CHECK_THROWS_WITH(r.get_array<double>("P", 2, 3), "state file: record 'P' has shape 3x2, expected 2x3");
  CHECK_THROWS_WITH(r.get_array<double>("P", -1, 3), "state file: record 'P' has shape 3x2, expected anyx3");
  CHECK_THROWS_WITH(r.get_array<float>("v", 4, 1), "state file: record 'v' has shape 3x1, expected 4x1");
  CHECK_THROWS_WITH(r.shape("k"), "state file: record 'k' has type u64, expected an array");
  CHECK_THROWS_AS(r.get_array<double>(std::string("bad\0name", 8)), StateFormatError);
  CHECK(r.get_array<double>("P", 3, 2)(2, 1) == 6.0);
  CHECK(r.get_string("name") == std::string("beta=2\0tail", 11));
}

TEST_CASE("serialization: the writer refuses invalid names, kinds and arrays", "[serialization]") {
  CHECK_THROWS_AS(StateWriter("", 1), std::invalid_argument);
  CHECK_THROWS_AS(StateWriter("Online Predictor", 1), std::invalid_argument);
  CHECK_THROWS_AS(StateWriter(std::string(256, 'k'), 1), std::invalid_argument);
  StateWriter w(std::string(255, 'k'), 1);
  CHECK_THROWS_WITH(w.put("", 1.0), Catch::Contains("record name must be"));
  CHECK_THROWS_AS(w.put("tab\there", 1.0), std::invalid_argument);
  CHECK_THROWS_AS(w.put("caf\xc3\xa9", 1.0), std::invalid_argument);
  CHECK_THROWS_AS(w.put(std::string(256, 'n'), 1.0), std::invalid_argument);
  const double x = 1.0;
  CHECK_THROWS_WITH(w.put_array("neg", &x, -1, 1), Catch::Contains("negative shape"));
  CHECK_THROWS_WITH(w.put_array("null", static_cast<const double*>(nullptr), 1, 1), Catch::Contains("null data"));
  CHECK_THROWS_AS(w.put("nullstr", static_cast<const char*>(nullptr)), std::invalid_argument);
  // Failed puts add nothing: the file still reads, with only the valid record.
  w.put(std::string(255, 'n'), 2.0);
  const StateReader r(w.bytes(), std::string(255, 'k'), 1);
  CHECK(r.names() == std::vector<std::string>{std::string(255, 'n')});
  CHECK(r.get_f64(std::string(255, 'n')) == 2.0);
}

TEST_CASE("serialization: save_state_file and load_state_file round trip and report I/O errors",
          "[serialization]") {
  const std::string file = sample_file();
  const std::string path = temp_path("roundtrip");
  onlinekf::save_state_file(path, "old contents");
  onlinekf::save_state_file(path, file);  // replaces it
  CHECK(onlinekf::load_state_file(path) == file);
  CHECK_FALSE(std::filesystem::exists(path + ".tmp"));
  CHECK(StateReader(onlinekf::load_state_file(path), "OnlinePredictor", 3).get_u64("k") == 123456789012345ull);
  CHECK_THROWS_AS(onlinekf::load_state_file(path, file.size() - 1), StateFormatError);
  CHECK(onlinekf::load_state_file(path, file.size()) == file);
  std::filesystem::remove(path);

  const std::string missing = path + ".missing/state";
  CHECK_THROWS_AS(onlinekf::load_state_file(missing), std::runtime_error);
  CHECK_THROWS_WITH(onlinekf::load_state_file(missing), Catch::Contains(missing) && Catch::Contains("cannot open"));
  CHECK_THROWS_WITH(onlinekf::save_state_file(missing, file), Catch::Contains(missing));
  CHECK_FALSE(std::filesystem::exists(missing));
}

/// Regular files in `dir` whose name starts with `prefix` (the target file and
/// any temporary file a save left next to it).
inline std::vector<std::string> files_starting_with(const std::filesystem::path& dir, const std::string& prefix) {
  std::vector<std::string> out;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name.compare(0, prefix.size(), prefix) == 0) out.push_back(name);
  }
  return out;
}

TEST_CASE("serialization: save_state_file leaves a user's '<path>.tmp' and no temporary file behind",
          "[serialization]") {
  // The nearest wrong behaviour: a fixed temporary name "<path>.tmp", which
  // overwrites (and then renames away) a file of the user's of that name.
  const std::string path = temp_path("user_tmp");
  const std::string user_tmp = path + ".tmp";
  {
    std::ofstream out(user_tmp, std::ios::binary);
    out << "the user's own file";
  }
  onlinekf::save_state_file(path, sample_file());
  onlinekf::save_state_file(path, "second");
  CHECK(onlinekf::load_state_file(path) == "second");
  REQUIRE(std::filesystem::exists(user_tmp));
  CHECK(onlinekf::load_state_file(user_tmp) == "the user's own file");
  // Exactly the target and the user's file: no temporary file is left.
  const std::filesystem::path p(path);
  auto names = files_starting_with(p.parent_path(), p.filename().string());
  std::sort(names.begin(), names.end());
  CHECK(names == std::vector<std::string>{p.filename().string(), p.filename().string() + ".tmp"});
  std::filesystem::remove(path);
  std::filesystem::remove(user_tmp);
}

TEST_CASE("serialization: a failed save_state_file keeps the old file and removes its temporary file",
          "[serialization]") {
  // The rename fails (the target is a nonempty directory): the error names
  // the path, and the directory holds nothing new afterwards.
  const std::filesystem::path dir(temp_path("failed_dir"));
  std::filesystem::create_directory(dir);
  const std::filesystem::path target = dir / "target";
  std::filesystem::create_directory(target);
  { std::ofstream(target / "inside") << "x"; }
  CHECK_THROWS_WITH(onlinekf::save_state_file(target.string(), sample_file()),
                    Catch::Contains(target.string()) && Catch::Contains("replace"));
  CHECK(files_starting_with(dir, "").size() == 1);  // only "target"
  CHECK(std::filesystem::is_directory(target));
  std::filesystem::remove_all(dir);
}

TEST_CASE("serialization: concurrent save_state_file calls on one path never leave a file that fails to load",
          "[serialization]") {
  // Two writers save different images to the same path while a reader loads
  // it.  With a fixed temporary name the writers truncate each other's
  // temporary file and one renames the other's half-written file into place
  // (or fails with "No such file or directory" on the rename).
  const std::string path = temp_path("concurrent");
  StateWriter wa("OnlinePredictor", 1);
  StateWriter wb("OnlinePredictor", 1);
  const Eigen::MatrixXd big_a = Eigen::MatrixXd::Constant(64, 64, 1.0);
  const Eigen::MatrixXd big_b = Eigen::MatrixXd::Constant(64, 64, 2.0);
  wa.put_array("m", big_a);
  wb.put_array("m", big_b);
  const std::string a = wa.bytes();
  const std::string b = wb.bytes();
  onlinekf::save_state_file(path, a);
  std::atomic<int> writer_errors{0};
  std::atomic<int> writers_done{0};
  auto writer = [&](const std::string& image) {
    for (int i = 0; i < 150; ++i) {
      try {
        onlinekf::save_state_file(path, image);
      } catch (const std::exception&) {
        ++writer_errors;
      }
    }
    ++writers_done;
  };
  std::thread t1(writer, std::cref(a));
  std::thread t2(writer, std::cref(b));
  int bad_loads = 0;
  int loads = 0;
  while (writers_done.load() < 2) {
    std::string got;
    try {
      got = onlinekf::load_state_file(path);
    } catch (const std::exception&) {
      got.clear();
    }
    ++loads;
    if (got != a && got != b) ++bad_loads;
  }
  t1.join();
  t2.join();
  CHECK(writer_errors.load() == 0);
  CHECK(bad_loads == 0);
  CHECK(loads > 0);
  const std::string last = onlinekf::load_state_file(path);
  CHECK((last == a || last == b));
  const std::filesystem::path p(path);
  CHECK(files_starting_with(p.parent_path(), p.filename().string()).size() == 1);
  std::filesystem::remove(path);
}
