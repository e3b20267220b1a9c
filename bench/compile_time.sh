#!/usr/bin/env bash
# Seconds to compile (-c, no link) a user's translation unit:
#   * the README's C++ example (between the readme-example markers), and the
#     same example including only the headers it uses instead of the
#     umbrella onlinekf.hpp;
#   * one small file per public header, each a minimal real use of the
#     header's main class or function;
#   * the Eigen baseline: a TU that only uses Eigen's LLT, HouseholderQR and
#     EigenSolver on dynamic matrices;
#   * the README example again against the precompiled library
#     (-DONLINEKF_PRECOMPILED=1: the headers declare the double
#     instantiations extern; the library is built first and the example is
#     linked against it once, to check that it links and runs).
# Each file is compiled RUNS times (default 3), the files taking turns, so
# that a change in the machine's load hits all of them alike; the table shows
# the medians and each one's ratio to the baseline of the same run.  Wall
# time is what a user waits; CPU time (user + sys of the compiler) is what the
# ratios to the baseline use, being less sensitive to other load.  On a shared
# machine compare ratios, not seconds.
#
# Environment: CXX (default g++), CXXFLAGS (default -O2), EIGEN3_INCLUDE_DIR
# (default: /usr/include/eigen3, else pkg-config eigen3), RUNS (default 3),
# KEEP=1 keeps the scratch directory, ONLY (an extended regular expression on
# the file names: readme, readme_own_headers, eigen_baseline, h_<header>,
# readme_precompiled) times only the matching files (the baseline always; the
# precompiled library is built only when readme_precompiled is timed), e.g.
# ONLY='^readme' for the README example's three variants.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
CXX=${CXX:-g++}
CXXFLAGS=${CXXFLAGS:--O2}
RUNS=${RUNS:-3}
eigen=${EIGEN3_INCLUDE_DIR:-}
if [[ -z $eigen ]]; then
  if [[ -f /usr/include/eigen3/Eigen/Dense ]]; then
    eigen=/usr/include/eigen3
  elif command -v pkg-config >/dev/null && pkg-config --exists eigen3; then
    eigen=$(pkg-config --variable=includedir eigen3)
    [[ -f $eigen/Eigen/Dense ]] || eigen=$(pkg-config --cflags-only-I eigen3 | sed 's/^-I//; s/ .*//')
  fi
fi
[[ -n $eigen && -f $eigen/Eigen/Dense ]] || { echo "compile_time.sh: Eigen not found; set EIGEN3_INCLUDE_DIR" >&2; exit 1; }

work=$(mktemp -d "${TMPDIR:-/tmp}/onlinekf-compile-time.XXXXXX")
if [[ ${KEEP:-0} == 1 ]]; then echo "scratch: $work"; else trap 'rm -rf "$work"' EXIT; fi
# shellcheck disable=SC2206
flags=(-std=c++17 $CXXFLAGS -I"$root/include" -isystem "$eigen")

# --- the translation units -------------------------------------------------
sed -n '/<!-- readme-example:begin -->/,/<!-- readme-example:end -->/p' "$root/README.md" |
  sed '/<!--/d; /^```/d' >"$work/readme.cpp"
grep -q 'int main' "$work/readme.cpp" || { echo "compile_time.sh: no example between the README markers" >&2; exit 1; }
cp "$work/readme.cpp" "$work/readme_precompiled.cpp"
# The example with the headers of the names it uses instead of the umbrella.
sed 's|^#include <onlinekf/onlinekf.hpp>$|#include <onlinekf/kalman_filter.hpp>\
#include <onlinekf/linear_system.hpp>\
#include <onlinekf/online_predictor.hpp>\
#include <onlinekf/options.hpp>\
#include <onlinekf/regret.hpp>\
#include <onlinekf/simulator.hpp>|' "$work/readme.cpp" >"$work/readme_own_headers.cpp"
grep -q 'online_predictor.hpp' "$work/readme_own_headers.cpp" ||
  { echo "compile_time.sh: the README example does not include onlinekf/onlinekf.hpp" >&2; exit 1; }

cat >"$work/eigen_baseline.cpp" <<'EOF'
#include <Eigen/Dense>
#include <iostream>
int main() {
  Eigen::MatrixXd A = Eigen::MatrixXd::Random(5, 5);
  Eigen::MatrixXd S = A * A.transpose() + Eigen::MatrixXd::Identity(5, 5);
  Eigen::LLT<Eigen::MatrixXd> llt(S);
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(A);
  Eigen::EigenSolver<Eigen::MatrixXd> es(A);
  std::cout << llt.matrixL().toDenseMatrix() << qr.householderQ() * Eigen::MatrixXd::Identity(5, 5)
            << es.eigenvalues() << "\n";
}
EOF

# One file per public header: header name, then the body of main().  The
# paper's Section V system (A, C) is declared for every file.
prelude='  Eigen::Matrix3d A;
  A << 1, 1, 0, 0, 1, 1, 0, 0, 0.9;
  const Eigen::RowVector3d C(1, 0, 0);
  const Eigen::Matrix3d I3 = Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 1, 1> I1 = Eigen::Matrix<double, 1, 1>::Identity();
  (void)C, (void)I3, (void)I1;'
headers=()
add_header() {  # add_header NAME BODY
  headers+=("$1")
  {
    echo "#include <onlinekf/$1.hpp>"
    echo '#include <iostream>'
    echo 'int main() {'
    echo "$prelude"
    echo "$2"
    echo '}'
  } >"$work/h_$1.cpp"
}
add_header linear_system '  onlinekf::LinearSystem<double> system(A, C, I3, I1);
  std::cout << system.spectral_radius() << system.is_observable() << system.is_noise_controllable() << "\n";'
add_header riccati '  const Eigen::MatrixXd X = onlinekf::solve_dare(Eigen::MatrixXd(A.transpose()), Eigen::MatrixXd(C.transpose()),
                                                Eigen::MatrixXd(I3), Eigen::MatrixXd(I1));
  std::cout << X << "\n";'
add_header kalman_filter '  onlinekf::SteadyStateKalmanFilter<double> kalman(onlinekf::LinearSystem<double>(A, C, I3, I1));
  Eigen::VectorXd y = Eigen::VectorXd::Ones(1), y_hat(1);
  for (int k = 0; k < 10; ++k) kalman.predict(y_hat), kalman.update(y);
  std::cout << y_hat << kalman.gain() << "\n";'
add_header simulator '  onlinekf::Simulator<double> simulator(onlinekf::LinearSystem<double>(A, C, I3, I1), 42);
  Eigen::VectorXd y(1);
  for (int k = 0; k < 10; ++k) simulator.step_into(y);
  std::cout << y << "\n";'
add_header closed_loop '  const Eigen::Vector3d B(0, 0, 1);
  const onlinekf::LinearSystem<double> plant(A, B, C, I3, I1);
  const Eigen::RowVector3d L(0.3, 1.2, 1.5);
  onlinekf::ClosedLoopSimulator<double> loop(plant, L, 7);
  Eigen::VectorXd y(1), u(1);
  for (int k = 0; k < 10; ++k) loop.step_into(y, u);
  std::cout << y << u << "\n";'
add_header markov_parameters '  const onlinekf::SteadyStateKalmanFilter<double> kalman(onlinekf::LinearSystem<double>(A, C, I3, I1));
  std::cout << onlinekf::markov_parameters(kalman, 4) << "\n";'
add_header online_predictor '  onlinekf::OnlinePredictorOptions options;
  options.t_init = 20;
  onlinekf::OnlinePredictor<double> online(1, options);
  Eigen::VectorXd y(1), y_online(1);
  for (int k = 0; k < 100; ++k) y(0) = 0.1 * k, online.predict(y_online), online.update(y);
  std::cout << y_online << "\n";'
add_header multi_step_predictor '  onlinekf::OnlinePredictorOptions options;
  options.t_init = 20;
  onlinekf::MultiStepPredictor<double> multi(1, 3, options);
  Eigen::VectorXd y(1);
  Eigen::MatrixXd forecast(1, 4);
  for (int k = 0; k < 100; ++k) y(0) = 0.1 * k, multi.predict(forecast), multi.update(y);
  std::cout << forecast << "\n";'
add_header input_predictor '  onlinekf::OnlinePredictorOptions options;
  options.t_init = 20;
  onlinekf::InputPredictor<double> learner(1, 1, options);
  Eigen::VectorXd y(1), u(1), y_online(1);
  for (int k = 0; k < 100; ++k) y(0) = 0.1 * k, u(0) = 1.0, learner.predict(y_online), learner.update(y, u);
  std::cout << y_online << "\n";'
add_header regret '  onlinekf::RegretTracker<double> regret(1);
  Eigen::VectorXd y = Eigen::VectorXd::Ones(1), a = Eigen::VectorXd::Zero(1), b = Eigen::VectorXd::Zero(1);
  for (int k = 0; k < 10; ++k) regret.add(y, a, b);
  std::cout << regret.regret() << "\n";'
add_header monte_carlo '  onlinekf::OnlinePredictorOptions options;
  options.t_init = 20;
  onlinekf::MonteCarloOptions mc;
  mc.n_steps = 100;
  mc.runs = 2;
  const auto result = onlinekf::monte_carlo(onlinekf::LinearSystem<double>(A, C, I3, I1), {options}, mc);
  std::cout << result.size() << "\n";'
add_header serialization '  onlinekf::StateWriter writer("Example", 1);
  writer.put_array("A", A);
  const onlinekf::StateReader reader(writer.bytes(), "Example", 1);
  std::cout << reader.get_array<double>("A") << "\n";'
add_header random '  onlinekf::NormalGenerator normal(1);
  Eigen::VectorXd x(3);
  normal.fill(x);
  std::cout << x << "\n";'
add_header example_systems '  std::cout << onlinekf::paper_system<double>().A() << "\n";'

# --- the files to time ------------------------------------------------------
all_files=(readme readme_own_headers eigen_baseline)
for h in "${headers[@]}"; do all_files+=("h_$h"); done
all_files+=(readme_precompiled)
files=()
for f in "${all_files[@]}"; do
  if [[ $f == eigen_baseline || -z ${ONLY:-} ]] || [[ $f =~ ${ONLY} ]]; then files+=("$f"); fi
done
timed() { [[ " ${files[*]} " == *" $1 "* ]]; }

# --- the precompiled library (same compiler and flags) ---------------------
pc_flags=("${flags[@]}" -DONLINEKF_PRECOMPILED=1)
lib_seconds=-
if timed readme_precompiled; then
echo "building the precompiled library (src/*.cpp) ..."
lib_start=$(date +%s)
pc_objects=()
for src in "$root"/src/*.cpp; do
  obj="$work/lib_$(basename "$src" .cpp).o"
  "$CXX" "${pc_flags[@]}" -c "$src" -o "$obj" &
  pc_objects+=("$obj")
done
wait
ar rcs "$work/libonlinekf_precompiled.a" "${pc_objects[@]}"
lib_seconds=$(($(date +%s) - lib_start))
# The README example links against it and runs (not timed).
"$CXX" "${pc_flags[@]}" "$work/readme_precompiled.cpp" "$work/libonlinekf_precompiled.a" -pthread \
  -o "$work/readme_precompiled"
"$work/readme_precompiled" >"$work/readme_precompiled.out" ||
  { echo "compile_time.sh: the README example linked against the library failed" >&2; exit 1; }
fi

# --- timing ----------------------------------------------------------------
declare -A wall cpu
TIMEFORMAT='%R %U %S'
load_before=$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?')
for ((run = 1; run <= RUNS; ++run)); do
  echo "run $run of $RUNS ..."
  for f in "${files[@]}"; do
    extra=()
    [[ $f == readme_precompiled ]] && extra=(-DONLINEKF_PRECOMPILED=1)
    if ! { time "$CXX" "${flags[@]}" "${extra[@]}" -c "$work/$f.cpp" -o "$work/$f.o" 2>"$work/$f.err"; } 2>"$work/$f.time"; then
      echo "compile_time.sh: $f.cpp does not compile:" >&2
      cat "$work/$f.err" >&2
      exit 1
    fi
    read -r real user sys <"$work/$f.time"
    wall[$f]+="$real "
    cpu[$f]+="$(awk -v u="$user" -v s="$sys" 'BEGIN { printf "%.2f", u + s }') "
  done
done
load_after=$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?')

median() { tr ' ' '\n' | sed '/^$/d' | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
base_wall=$(echo "${wall[eigen_baseline]}" | median)
base_cpu=$(echo "${cpu[eigen_baseline]}" | median)

cpu_model=$(lscpu 2>/dev/null | sed -n 's/^Model name: *//p' | head -n1)
[[ -n $cpu_model ]] || cpu_model=$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo 2>/dev/null | head -n1)
echo
echo "CPU: ${cpu_model:-unknown}, $(nproc 2>/dev/null || echo '?') logical cores; load average ${load_before} before, ${load_after} after"
echo "Compiler: $("$CXX" --version | head -n1); flags: -std=c++17 $CXXFLAGS -c; Eigen: $eigen"
echo "Median of $RUNS runs, files taking turns.  x baseline: ratio to the Eigen baseline TU of the same run."
echo "(The precompiled library itself, src/*.cpp, built in ${lib_seconds} s wall, its files in parallel.)"
echo
printf '| %-44s | %8s | %10s | %8s | %10s |\n' "translation unit" "wall s" "x baseline" "CPU s" "x baseline"
printf '| %-44s | %8s | %10s | %8s | %10s |\n' "---" "---:" "---:" "---:" "---:"
row() {  # row LABEL FILE
  local w c
  w=$(echo "${wall[$2]}" | median)
  c=$(echo "${cpu[$2]}" | median)
  printf '| %-44s | %8.1f | %10.2f | %8.1f | %10.2f |\n' "$1" "$w" "$(awk -v a="$w" -v b="$base_wall" 'BEGIN { print a / b }')" \
    "$c" "$(awk -v a="$c" -v b="$base_cpu" 'BEGIN { print a / b }')"
}
row "Eigen baseline (LLT, HouseholderQR, EigenSolver)" eigen_baseline
timed readme && row "README example, header-only" readme
timed readme_own_headers && row "README example, own headers, header-only" readme_own_headers
timed readme_precompiled && row "README example, onlinekf::precompiled" readme_precompiled
for h in "${headers[@]}"; do timed "h_$h" && row "$h.hpp" "h_$h"; done
exit 0
