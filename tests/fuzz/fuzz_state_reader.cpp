// libFuzzer harness for the state file reader (StateReader of
// include/onlinekf/detail/state_file.hpp) and the restore of every class.
//
// Build: cmake --preset fuzz && cmake --build --preset fuzz (clang++,
// -fsanitize=fuzzer,address,undefined); run: tests/fuzz/run_fuzz.sh.
//
// Each input is read twice:
//   1. as it is, expecting kind "OnlinePredictor" and payload version <= 2:
//      the magic, version, length and CRC checks;
//   2. "resealed": with the header's length field and the CRC-32 rewritten to
//      match the input, expecting the kind the input itself declares and a
//      payload version <= 7, so that mutations reach the kind, version and
//      record checks instead of stopping at the checksum.
// Whenever the reader accepts a file, the harness calls every accessor on
// every record (and on a missing name), checks that the accessor of the
// record's own type succeeds, and rebuilds the file with StateWriter from the
// values read: the rebuilt image must equal the input byte for byte (the
// format is canonical, so a difference is a reader or writer bug).
//
// Then, if the file declares the kind of one of the persistent classes
// (OnlinePredictor, MultiStepPredictor, InputPredictor, AggregatedPredictor,
// the Kalman filter),
// that class's deserialize() runs on it: its consistency checks (epoch
// schedule, shapes, finite values) must turn every impossible state into a
// StateFormatError (or, for the filter, a DareError for a model without a
// filter), and a restored object must then predict and update a few steps
// without any sanitizer report (update() may only throw std::domain_error,
// the documented overflow of a re-fit).
//
// The only exception allowed to leave StateReader or its accessors is
// onlinekf::StateFormatError; any other exception, a sanitizer report, an
// allocation above -malloc_limit_mb, or a failed check aborts: a finding.
#include <onlinekf/aggregated_predictor.hpp>
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/serialization.hpp>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace {

[[noreturn]] void fuzz_state_fail(const char* what, const std::string& name) {
  std::fprintf(stderr, "fuzz_state_reader: %s (record '%s')\n", what, name.c_str());
  std::abort();
}

// Calls f(); a StateFormatError counts as "rejected", anything else escapes.
template <typename F>
bool fuzz_state_accepts(F&& f) {
  try {
    f();
    return true;
  } catch (const onlinekf::StateFormatError&) {
    return false;
  }
}

// Every accessor on every record; then the rebuilt image must equal `bytes`.
void fuzz_state_exercise(const onlinekf::StateReader& r, const std::string& bytes) {
  using onlinekf::StateType;
  onlinekf::StateWriter w(r.kind(), r.payload_version());
  for (const std::string& name : r.names()) {
    if (!r.has(name)) fuzz_state_fail("names() lists a record that has() denies", name);
    const StateType type = r.type(name);
    // Every accessor must either succeed or throw StateFormatError.
    const bool u64 = fuzz_state_accepts([&] { (void)r.get_u64(name); });
    const bool f64 = fuzz_state_accepts([&] { (void)r.get_f64(name); });
    const bool b = fuzz_state_accepts([&] { (void)r.get_bool(name); });
    const bool s = fuzz_state_accepts([&] { (void)r.get_string(name); });
    const bool ad = fuzz_state_accepts([&] { (void)r.get_array<double>(name); });
    const bool af = fuzz_state_accepts([&] { (void)r.get_array<float>(name); });
    const bool au = fuzz_state_accepts([&] { (void)r.get_array<std::uint64_t>(name); });
    fuzz_state_accepts([&] { (void)r.get_array<float>(name, 3, 1); });
    fuzz_state_accepts([&] { (void)r.get_array<std::uint64_t>(name, -1, 1); });
    fuzz_state_accepts([&] { (void)r.get_array<double>(name, 2, 2); });
    const bool shaped = fuzz_state_accepts([&] { (void)r.shape(name); });
    // Exactly the accessor of the record's own type succeeds.
    const int accepted = int(u64) + int(f64) + int(b) + int(s) + int(ad) + int(af) + int(au);
    if (accepted != 1) fuzz_state_fail("not exactly one typed accessor accepts the record", name);
    const bool is_array = type == StateType::F64Array || type == StateType::F32Array || type == StateType::U64Array;
    if (shaped != is_array) fuzz_state_fail("shape() disagrees with type()", name);
    switch (type) {
      case StateType::U64:
        if (!u64) fuzz_state_fail("get_u64 refuses a u64 record", name);
        w.put(name, r.get_u64(name));
        break;
      case StateType::F64:
        if (!f64) fuzz_state_fail("get_f64 refuses an f64 record", name);
        w.put(name, r.get_f64(name));
        break;
      case StateType::Bool:
        if (!b) fuzz_state_fail("get_bool refuses a bool record", name);
        w.put(name, r.get_bool(name));
        break;
      case StateType::String:
        if (!s) fuzz_state_fail("get_string refuses a string record", name);
        w.put(name, r.get_string(name));
        break;
      case StateType::F64Array: {
        if (!ad) fuzz_state_fail("get_array<double> refuses an f64 array", name);
        const auto a = r.get_array<double>(name);
        if (std::make_pair(a.rows(), a.cols()) != r.shape(name)) fuzz_state_fail("array shape differs", name);
        w.put_array(name, a);
        break;
      }
      case StateType::F32Array: {
        if (!af) fuzz_state_fail("get_array<float> refuses an f32 array", name);
        const auto a = r.get_array<float>(name);
        if (std::make_pair(a.rows(), a.cols()) != r.shape(name)) fuzz_state_fail("array shape differs", name);
        w.put_array(name, a);
        break;
      }
      case StateType::U64Array: {
        if (!au) fuzz_state_fail("get_array<uint64_t> refuses a u64 array", name);
        const auto a = r.get_array<std::uint64_t>(name);
        if (std::make_pair(a.rows(), a.cols()) != r.shape(name)) fuzz_state_fail("array shape differs", name);
        w.put_array(name, a);
        break;
      }
      default:
        fuzz_state_fail("type() returned an unknown tag", name);
    }
  }
  // A name that is not in the file (a record name is at most 255 bytes).
  const std::string missing(256, 'x');
  if (r.has(missing) || fuzz_state_accepts([&] { (void)r.get_f64(missing); }))
    fuzz_state_fail("a missing record was found", missing.substr(0, 8));
  if (r.record_count() != w.record_count()) fuzz_state_fail("record count differs after rebuilding", "");
  if (w.bytes() != bytes) fuzz_state_fail("the rebuilt file differs from the input", "");
}

void fuzz_state_read(const std::string& bytes, std::string_view kind, std::uint32_t max_version) {
  try {
    const onlinekf::StateReader r(bytes, kind, max_version);
    if (r.kind() != kind) fuzz_state_fail("accepted a file of another kind", "");
    if (r.payload_version() > max_version) fuzz_state_fail("accepted a newer payload version", "");
    fuzz_state_exercise(r, bytes);
  } catch (const onlinekf::StateFormatError& e) {
    // Rejected: the only allowed failure.  Messages start with "state file".
    if (std::string_view(e.what()).substr(0, 10) != "state file") fuzz_state_fail("message without prefix", e.what());
  }
}

// deserialize() of class P, then a few steps with `step`.
template <typename P, typename Step>
void fuzz_state_restore(const std::string& bytes, Step step) {
  std::optional<P> p;
  try {
    p.emplace(P::deserialize(bytes));
  } catch (const onlinekf::StateFormatError&) {
    return;
  } catch (const onlinekf::DareError&) {
    return;  // the filter's model has no stabilizing DARE solution
  }
  try {
    for (int i = 0; i < 3; ++i) step(*p, i);
  } catch (const std::domain_error&) {
    // a re-fit overflowed: documented, and the object is unchanged
  }
}

void fuzz_state_classes(const std::string& bytes, std::string_view kind) {
  // Steps only for small objects (a hostile m would make the harness allocate).
  if (kind == "OnlinePredictor") {
    fuzz_state_restore<onlinekf::OnlinePredictor<double>>(bytes, [](auto& p, int i) {
      if (p.m() > 16) return;
      (void)p.predict();
      p.update(Eigen::VectorXd::Constant(p.m(), 0.5 + i));
    });
  } else if (kind == "MultiStepPredictor") {
    fuzz_state_restore<onlinekf::MultiStepPredictor<double>>(bytes, [](auto& p, int i) {
      if (p.m() > 16) return;
      (void)p.predict();
      p.update(Eigen::VectorXd::Constant(p.m(), 0.5 - i));
    });
  } else if (kind == "InputPredictor") {
    fuzz_state_restore<onlinekf::InputPredictor<double>>(bytes, [](auto& p, int i) {
      if (p.m() > 16 || p.q() > 16) return;
      (void)p.predict();
      p.update(Eigen::VectorXd::Constant(p.m(), 0.5 * i), Eigen::VectorXd::Constant(p.q(), 1.0));
    });
  } else if (kind == "AggregatedPredictor") {
    // The members' images are nested files with their own checksums; the
    // aggregate's records (the owner of the one history, k, the losses) and
    // the members' agreement are what its deserialize() checks.
    fuzz_state_restore<onlinekf::AggregatedPredictor<double>>(bytes, [](auto& p, int i) {
      if (p.m() > 16) return;
      (void)p.predict();
      p.update(Eigen::VectorXd::Constant(p.m(), 0.25 * i));
    });
  } else if (kind == "SteadyStateKalmanFilter") {
    fuzz_state_restore<onlinekf::SteadyStateKalmanFilter<double>>(bytes, [](auto& f, int i) {
      (void)f.predict();
      f.update(Eigen::VectorXd::Constant(f.system().m(), 1.0 + i));
    });
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  fuzz_state_read(input, "OnlinePredictor", 2);

  // Resealed: length field and CRC made valid, the input's own kind expected.
  // (Payload versions 8 and up are refused: that check gets fuzzed too.)
  if (input.size() >= 24) {
    std::string sealed = input;
    for (int i = 0; i < 8; ++i) sealed[12 + std::size_t(i)] = static_cast<char>((std::uint64_t(size) >> (8 * i)) & 0xFF);
    const std::uint32_t crc = onlinekf::detail::crc32(std::string_view(sealed).substr(0, size - 4));
    for (int i = 0; i < 4; ++i) sealed[size - 4 + std::size_t(i)] = static_cast<char>((crc >> (8 * i)) & 0xFF);
    const std::size_t kind_length = static_cast<unsigned char>(sealed[20]);
    const std::string_view kind =
        21 + kind_length <= size ? std::string_view(sealed).substr(21, kind_length) : std::string_view("OnlinePredictor");
    fuzz_state_read(sealed, kind, 7);
    fuzz_state_classes(sealed, kind);
  }
  return 0;
}
