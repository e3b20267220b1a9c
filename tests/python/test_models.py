"""LinearSystem, solve_dare, SteadyStateKalmanFilter, markov_parameters,
paper_system and LinearSystem.simulate.

Expected values: scipy.linalg.solve_discrete_are, numpy linear algebra written
in the tests (gain, innovation covariance, closed-loop eigenvalues, Markov
parameters, filter recursion, input response), the paper's Section V matrices,
and the Gaussian laws of the simulated noises (statistical checks with
variance-derived bands).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.linalg as sla

import onlinekf


def paper_matrices():
    """The Section V system of Tsiamis & Pappas, typed in from the paper."""
    A = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.9]])
    return A, np.array([[1.0, 0.0, 0.0]]), np.eye(3), np.eye(1)

# ---------------------------------------------------------------------------
# random systems, stabilizable / detectable by construction


def _pbh_margin(A: np.ndarray, B: np.ndarray) -> float:
    """min over eigenvalues |lambda| >= 1 - 1e-6 of sigma_min([A - lambda I, B]).

    Positive (>= 0.1 below) means every non-strictly-stable mode is
    controllable through B with a margin: (A, B) is stabilizable.
    """
    n = A.shape[0]
    margin = np.inf
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1 - 1e-6:
            M = np.hstack([A - lam * np.eye(n), B])
            margin = min(margin, np.linalg.svd(M, compute_uv=False)[-1])
    return margin


def _random_psd(rng, k: int, floor: float) -> np.ndarray:
    W = rng.standard_normal((k, k))
    return W @ W.T / k + floor * np.eye(k)


def random_filter_system(rng):
    """(A, C, Q, R) with n in 1..5, m in 1..3, (A, C) detectable, Q > 0.

    A is scaled to a spectral radius in [0.3, 1.3] (so about a third of the
    systems are unstable); rejection sampling keeps only systems whose
    unstable modes are observable with PBH margin 0.1 (detectability of
    (A, C) = stabilizability of (A^T, C^T)).  Q = W W^T / n + 0.1 I is
    positive definite, so (A, Q^{1/2}) is controllable.
    """
    while True:
        n = int(rng.integers(1, 6))
        m = int(rng.integers(1, 4))
        A = rng.standard_normal((n, n))
        A *= rng.uniform(0.3, 1.3) / np.max(np.abs(np.linalg.eigvals(A)))
        C = rng.standard_normal((m, n))
        Q = _random_psd(rng, n, 0.1)
        R = _random_psd(rng, m, 0.1)
        if _pbh_margin(A.T, C.T) >= 0.1:
            return A, C, Q, R


def random_control_system(rng):
    """(A, B, Q, R) for the control-form DARE: (A, B) stabilizable, Q > 0."""
    while True:
        n = int(rng.integers(1, 6))
        q = int(rng.integers(1, 4))
        A = rng.standard_normal((n, n))
        A *= rng.uniform(0.3, 1.3) / np.max(np.abs(np.linalg.eigvals(A)))
        B = rng.standard_normal((n, q))
        Q = _random_psd(rng, n, 0.1)
        R = _random_psd(rng, q, 0.1)
        if _pbh_margin(A, B) >= 0.1:
            return A, B, Q, R


N_RANDOM = 60
# One generator, fixed seed: the same 60 systems every run.
_RNG_FILTER = np.random.default_rng(20240601)
FILTER_SYSTEMS = [random_filter_system(_RNG_FILTER) for _ in range(N_RANDOM)]
_RNG_CONTROL = np.random.default_rng(777)
CONTROL_SYSTEMS = [random_control_system(_RNG_CONTROL) for _ in range(N_RANDOM)]


def test_random_systems_cover_the_required_dimensions():
    ns = {A.shape[0] for A, _, _, _ in FILTER_SYSTEMS}
    ms = {C.shape[0] for _, C, _, _ in FILTER_SYSTEMS}
    assert ns == {1, 2, 3, 4, 5}
    assert ms == {1, 2, 3}
    unstable = sum(np.max(np.abs(np.linalg.eigvals(A))) >= 1 for A, _, _, _ in FILTER_SYSTEMS)
    assert unstable >= 5  # the DARE is exercised beyond the trivial stable case
    qs = {B.shape[1] for _, B, _, _ in CONTROL_SYSTEMS}
    assert qs == {1, 2, 3}


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))


# Tolerances against scipy: both solvers are backward stable and these DAREs
# are well conditioned (cond(P) < 1e2, PBH margin >= 0.1).  Measured when the
# test was written: max relative difference 1.5e-14 for P and X, 5.2e-15 for
# K over the 60 systems; 1e-10 leaves four orders of magnitude of headroom.
RTOL_DARE = 1e-10


@pytest.mark.parametrize("index", range(N_RANDOM))
def test_solve_dare_matches_scipy(index):
    A, B, Q, R = CONTROL_SYSTEMS[index]
    X = onlinekf.solve_dare(A, B, Q, R)
    X_ref = sla.solve_discrete_are(A, B, Q, R)
    assert X.shape == (A.shape[0], A.shape[0])
    assert X.dtype == np.float64
    assert _rel(X, X_ref) <= RTOL_DARE
    # The closed loop of the returned X is stable (stabilizing solution).
    Kc = np.linalg.solve(R + B.T @ X_ref @ B, B.T @ X_ref @ A)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ Kc))) < 1


@pytest.mark.parametrize("index", range(N_RANDOM))
def test_kalman_filter_matches_scipy(index):
    A, C, Q, R = FILTER_SYSTEMS[index]
    kf = onlinekf.SteadyStateKalmanFilter(onlinekf.LinearSystem(A, C, Q, R))
    # Filter DARE (eq. 6) as the dual control DARE, solved by scipy.
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    Rbar = C @ P @ C.T + R
    K = A @ P @ C.T @ np.linalg.inv(Rbar)
    assert _rel(kf.P, P) <= RTOL_DARE
    assert _rel(kf.K, K) <= RTOL_DARE
    assert _rel(kf.innovation_covariance, Rbar) <= RTOL_DARE
    assert kf.P.shape == P.shape and kf.K.shape == K.shape
    # Eigenvalues of a non-normal matrix move by up to cond(V) * ||dF||; with
    # ||dF|| ~ 1e-14 and these random matrices the measured difference was
    # below 1e-14.  1e-8 allows eigenvector condition numbers up to 1e5.
    rho = np.max(np.abs(np.linalg.eigvals(A - K @ C)))
    assert kf.closed_loop_spectral_radius == pytest.approx(rho, rel=1e-8, abs=1e-12)
    assert kf.closed_loop_spectral_radius < 1
    # The filter's solve_dare is the same as calling solve_dare on the dual.
    assert _rel(onlinekf.solve_dare(A.T, C.T, Q, R), P) <= RTOL_DARE


def markov_reference(A, C, K, p):
    """[C F^{p-1} K, ..., C F K, C K] with F = A - K C (eq. 8), oldest first."""
    F = A - K @ C
    blocks = []
    FjK = K.copy()
    for _ in range(p):
        blocks.append(C @ FjK)
        FjK = F @ FjK
    return np.hstack(blocks[::-1])


@pytest.mark.parametrize("index", range(0, N_RANDOM, 3))
def test_markov_parameters_match_numpy_loop(index):
    A, C, Q, R = FILTER_SYSTEMS[index]
    system = onlinekf.LinearSystem(A, C, Q, R)
    kf = onlinekf.SteadyStateKalmanFilter(system)
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    m = C.shape[0]
    scale = np.linalg.norm(C) * np.linalg.norm(K)
    for p in (1, 2, 5):
        G_ref = markov_reference(A, C, K, p)
        for obj in (system, kf):
            G = onlinekf.markov_parameters(obj, p)
            assert G.shape == (m, m * p)
            # K agrees with scipy's to ~1e-14 relative; C F^j K inherits
            # that error times ||C|| ||F^j|| ||K||.
            np.testing.assert_allclose(G, G_ref, rtol=1e-9, atol=1e-10 * scale)


def test_markov_parameters_closed_form_scalar():
    # Scalar system a = 0.5, c = q = r = 1.  The filter DARE
    #   P = a^2 P - a^2 P^2 / (P + 1) + 1,
    # times (P + 1): P^2 + P = a^2 P + P + 1, i.e. P^2 - a^2 P - 1 = 0, whose
    # positive root is P = (a^2 + sqrt(a^4 + 4)) / 2.  k = a P / (P + 1),
    # f = a - k, and G_3 = [f^2 k, f k, k].
    a = 0.5
    P = (a**2 + np.sqrt(a**4 + 4)) / 2
    k = a * P / (P + 1)
    f = a - k
    kf = onlinekf.SteadyStateKalmanFilter(onlinekf.LinearSystem([[a]], [[1.0]], [[1.0]], [[1.0]]))
    assert kf.P[0, 0] == pytest.approx(P, rel=1e-13)
    assert kf.K[0, 0] == pytest.approx(k, rel=1e-13)
    G = onlinekf.markov_parameters(kf, 3)
    np.testing.assert_allclose(G, [[f**2 * k, f * k, k]], rtol=1e-12)


def test_markov_parameters_rejects_bad_arguments(paper):
    system = onlinekf.paper_system()
    with pytest.raises(ValueError, match=r"^p\b"):
        onlinekf.markov_parameters(system, 0)
    with pytest.raises(ValueError, match="system_or_filter"):
        onlinekf.markov_parameters(np.eye(3), 2)


# ---------------------------------------------------------------------------
# solve_dare preconditions

_A2 = np.diag([2.0, 0.5])


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        # R not positive definite.
        ((_A2, np.eye(2), np.eye(2), -np.eye(2)), r"\bR\b.*positive definite"),
        ((_A2, np.eye(2), np.eye(2), np.zeros((2, 2))), r"\bR\b.*positive definite"),
        # Q not positive semidefinite (eigenvalue -1).
        ((_A2, np.eye(2), np.diag([1.0, -1.0]), np.eye(2)), r"\bQ\b.*semidefinite"),
        # Q not symmetric.
        ((_A2, np.eye(2), np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(2)), r"\bQ\b.*symmetric"),
        # The unstable mode lambda = 2 (first coordinate) is not reached by B.
        ((_A2, np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)), r"stabilizable"),
        # The unstable mode lambda = 2 is not seen by Q.
        ((_A2, np.eye(2), np.diag([0.0, 1.0]), np.eye(2)), r"detectable"),
        # A unit-circle mode is not stabilizable either (|lambda| >= 1).
        ((np.diag([1.0, 0.5]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)), r"stabilizable"),
    ],
)
def test_solve_dare_failed_preconditions_raise_value_error(args, pattern):
    with pytest.raises(ValueError, match=pattern):
        onlinekf.solve_dare(*args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"A": np.ones((2, 3))}, "A"),
        ({"B": np.ones((3, 1))}, "B"),
        ({"Q": np.eye(3)}, "Q"),
        ({"R": np.eye(2)}, "R"),
        ({"A": [[np.nan, 0.0], [0.0, 0.5]]}, "A"),
        ({"B": [[np.inf], [1.0]]}, "B"),
        ({"Q": "identity"}, "Q"),
        ({"R": [[1.0 + 1.0j]]}, "R"),
        ({"A": np.zeros((2, 2, 2))}, "A"),
    ],
)
def test_solve_dare_invalid_arguments_name_the_argument(kwargs, name):
    args = {"A": np.diag([0.5, 0.2]), "B": np.array([[1.0], [0.0]]), "Q": np.eye(2), "R": np.eye(1)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"(^|: ){name}\b"):
        onlinekf.solve_dare(args["A"], args["B"], args["Q"], args["R"])


@pytest.mark.parametrize("r", [1e-6, 1e-8, 1e-10, 1e-12])
def test_kalman_filter_with_small_measurement_noise_matches_scipy(r):
    """R = r I, m = 2 < n = 3: a well-posed filter DARE for every r > 0.

    C P C^T is positive definite, so S = R + C P C^T stays well conditioned as
    r -> 0 and scipy solves every case with a relative residual ~1e-16.
    The solution must agree with scipy to 1e-8 relative (a backward-stable
    solver on this problem is accurate to ~1e-14).
    """
    A, _, C, Q, _ = _system_with_input()
    R = r * np.eye(2)
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    kf = onlinekf.SteadyStateKalmanFilter(onlinekf.LinearSystem(A, C, Q, R))
    assert _rel(kf.P, P) <= 1e-8
    assert _rel(onlinekf.solve_dare(A.T, C.T, Q, R), P) <= 1e-8


def test_kalman_filter_dare_failure_messages_name_the_filter_condition():
    """A filter whose (A, C) is not detectable must say so.

    The filter DARE is solved as the dual control DARE (A^T, C^T); a message
    about "(A, B) is not stabilizable" (there is no B) or, for an
    unstabilizable (A, Q^{1/2}), "(A, Q) is not detectable" is the dual's
    wording with the conditions swapped.  SteadyStateKalmanFilter documents
    "Throws DareError when (A, C) is not detectable, (A, Q^{1/2}) not
    stabilizable".
    """
    A = np.diag([2.0, 0.5])
    undetectable = onlinekf.LinearSystem(A, [[0.0, 1.0]], np.eye(2), np.eye(1))
    with pytest.raises(ValueError) as info:
        onlinekf.SteadyStateKalmanFilter(undetectable)
    assert re.search(r"not detectable", str(info.value)), str(info.value)
    unstabilizable = onlinekf.LinearSystem(A, [[1.0, 1.0]], np.diag([0.0, 1.0]), np.eye(1))
    with pytest.raises(ValueError) as info:
        onlinekf.SteadyStateKalmanFilter(unstabilizable)
    assert re.search(r"not stabilizable", str(info.value)), str(info.value)


# ---------------------------------------------------------------------------
# LinearSystem


def test_paper_system_is_section_v(paper):
    A, C, Q, R = paper
    s = onlinekf.paper_system()
    assert np.array_equal(s.A, A)
    assert np.array_equal(s.C, C)
    assert np.array_equal(s.Q, Q)
    assert np.array_equal(s.R, R)
    assert (s.n, s.m, s.q) == (3, 1, 0)
    assert s.B.shape == (3, 0)
    # Eigenvalues 1, 1, 0.9 (upper triangular).
    assert s.spectral_radius == pytest.approx(1.0, abs=1e-7)
    assert s.is_observable()
    assert s.is_noise_controllable()


def test_example_systems_are_the_papers(paper):
    """paper_system_with_input() and stable_two_output_system(), the one definition of the
    experiments' systems, against the matrices typed in from the paper and support.py."""
    import support

    A, C, Q, R = paper
    s = onlinekf.paper_system_with_input()
    for got, want in ((s.A, A), (s.B, support.PAPER_B), (s.C, C), (s.Q, Q), (s.R, R)):
        assert np.array_equal(got, want)
    s = onlinekf.stable_two_output_system()
    for got, want in ((s.A, support.STABLE_A), (s.C, support.STABLE_C), (s.Q, support.STABLE_Q), (s.R, support.STABLE_R)):
        assert np.array_equal(got, want)
    assert s.q == 0 and s.spectral_radius < 1


@pytest.mark.parametrize("system", ["paper", "stable"])
def test_lqr_gain_matches_scipy(system):
    import support

    A, B = (support.PAPER_A, support.PAPER_B) if system == "paper" else (support.STABLE_A, support.STABLE_B)
    Qc, Rc = np.diag([1.0, 2.0, 0.5]), np.array([[0.7]])
    L = onlinekf.lqr_gain(A, B, Qc, Rc)
    ref = support.lqr_gain(A, B, Qc, Rc)  # scipy's control DARE
    assert L.shape == (1, 3)
    np.testing.assert_allclose(L, ref, rtol=1e-9, atol=1e-12)
    assert max(abs(np.linalg.eigvals(A - B @ L))) < 1
    for args, name in (((A[:2], B, Qc, Rc), "A"), ((A, B, Qc, [[np.nan]]), "R"), ((A, B, "I", Rc), "Q")):
        with pytest.raises(ValueError, match=rf"(^|: ){name}\b"):
            onlinekf.lqr_gain(*args)
    with pytest.raises(ValueError, match="stabilizable"):
        onlinekf.lqr_gain(np.diag([2.0, 0.5]), [[0.0], [1.0]], np.eye(2), np.eye(1))


def test_linear_system_properties_round_trip():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2))
    C = rng.standard_normal((3, 4))
    Q = _random_psd(rng, 4, 0.1)
    R = _random_psd(rng, 3, 0.1)
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    assert (s.n, s.m, s.q) == (4, 3, 2)
    for got, want in ((s.A, A), (s.B, B), (s.C, C), (s.Q, Q), (s.R, R)):
        assert got.dtype == np.float64
        assert np.array_equal(got, want)
    assert s.spectral_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(A))), rel=1e-12)
    assert "n=4" in repr(s) and "m=3" in repr(s) and "q=2" in repr(s)


def _obsv_rank(A, C):
    n = A.shape[0]
    return np.linalg.matrix_rank(np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(n)]))


def _noise_ctrb_rank(A, Q):
    n = A.shape[0]
    w, V = np.linalg.eigh(Q)
    Qh = V @ np.diag(np.sqrt(np.maximum(w, 0.0))) @ V.T
    return np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(A, i) @ Qh for i in range(n)]))


@pytest.mark.parametrize(
    ("A", "C", "Q"),
    [
        (paper_matrices()[0], [[1.0, 0.0, 0.0]], np.eye(3)),
        (paper_matrices()[0], [[0.0, 0.0, 1.0]], np.diag([1.0, 0.0, 0.0])),  # unobservable / uncontrollable
        (paper_matrices()[0], [[0.0, 1.0, 0.0]], np.diag([0.0, 0.0, 1.0])),  # unobservable / controllable
        (np.diag([0.5, 0.7]), [[1.0, 0.0]], np.diag([1.0, 0.0])),
        (np.diag([0.5, 0.7]), [[1.0, 1.0]], np.diag([1.0, 1.0])),
    ],
)
def test_observability_and_noise_controllability_match_numpy_rank(A, C, Q):
    A = np.asarray(A)
    C = np.asarray(C)
    s = onlinekf.LinearSystem(A, C, Q, np.eye(C.shape[0]))
    assert s.is_observable() == (_obsv_rank(A, C) == A.shape[0])
    assert s.is_noise_controllable() == (_noise_ctrb_rank(A, Q) == A.shape[0])


def test_observability_cases_are_both_true_and_false():
    # Guards the parametrized test above against a degenerate case list.
    A = paper_matrices()[0]
    assert _obsv_rank(A, np.array([[1.0, 0.0, 0.0]])) == 3
    assert _obsv_rank(A, np.array([[0.0, 0.0, 1.0]])) == 1
    assert _noise_ctrb_rank(A, np.diag([0.0, 0.0, 1.0])) == 3
    assert _noise_ctrb_rank(A, np.diag([1.0, 0.0, 0.0])) == 1


def test_linear_system_input_forms_are_equivalent():
    """C/F order, lists, int arrays, 1-D C and scalar R give identical systems."""
    A = np.array([[0.5, 0.25, 0.0], [-0.125, 0.75, 0.5], [0.0, 0.0, 0.25]])  # not symmetric
    C = np.array([[1.0, 0.0, 2.0]])
    Q = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])  # integer valued
    R = np.array([[3.0]])
    B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 2.0]])
    reference = onlinekf.LinearSystem(A, C, Q, R, B=B)
    kf_ref = onlinekf.SteadyStateKalmanFilter(reference)
    variants = [
        (np.asfortranarray(A), np.asfortranarray(C), np.asfortranarray(Q), np.asfortranarray(R), np.asfortranarray(B)),
        (A.tolist(), C.tolist(), Q.tolist(), R.tolist(), B.tolist()),
        (A, C[0], Q.astype(np.int64), 3, B.astype(np.int32)),  # 1-D C is one output row
        (A, C[0].tolist(), Q.astype(np.int8), [[3]], B.astype(np.uint16)),
        (A.T.copy().T, C, Q.astype(">f8"), np.float32(3.0), B),  # big-endian Q, 0-d R
        (np.vstack([A, A])[:3], C.astype(np.float32), Q.astype(np.uint8), R, B),
    ]
    for A_, C_, Q_, R_, B_ in variants:
        s = onlinekf.LinearSystem(A_, C_, Q_, R_, B=B_)
        for got, want in ((s.A, reference.A), (s.B, reference.B), (s.C, reference.C), (s.Q, reference.Q), (s.R, reference.R)):
            assert np.array_equal(got, want)
        kf = onlinekf.SteadyStateKalmanFilter(s)
        assert np.array_equal(kf.P, kf_ref.P)
        assert np.array_equal(kf.K, kf_ref.K)
    # Strided (non-contiguous) and reversed views are read correctly.
    big = np.zeros((6, 6))
    big[::2, ::2] = A
    s = onlinekf.LinearSystem(big[::2, ::2], C, Q, R)
    assert np.array_equal(s.A, A)
    s = onlinekf.LinearSystem(A[::-1, ::-1][::-1, ::-1], C, Q, R)
    assert np.array_equal(s.A, A)
    # A 1-D B is one input column.
    s = onlinekf.LinearSystem(A, C, Q, R, B=B[:, 0])
    assert np.array_equal(s.B, B[:, :1])


_GOOD = {
    "A": np.diag([0.5, 0.25]),
    "C": np.array([[1.0, 1.0]]),
    "Q": np.eye(2),
    "R": np.eye(1),
    "B": np.array([[1.0], [0.0]]),
}


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("A", np.ones((2, 3))),
        ("A", [[np.nan, 0.0], [0.0, 0.5]]),
        ("A", [[np.inf, 0.0], [0.0, 0.5]]),
        ("A", [["a", "b"], ["c", "d"]]),
        ("A", np.array([[object(), 1], [1, 1]], dtype=object)),
        ("A", np.eye(2) + 0j),
        ("A", None),
        ("A", [[1.0, 2.0], [3.0]]),
        ("A", np.zeros((2, 2, 1))),
        ("A", np.zeros((0, 0))),
        ("C", np.ones((1, 3))),
        ("C", [[np.nan, 1.0]]),
        ("C", "C"),
        ("C", np.zeros((0, 2))),
        ("Q", np.eye(3)),
        ("Q", -np.eye(2)),
        ("Q", [[1.0, 0.5], [0.0, 1.0]]),
        ("Q", [[1.0, np.nan], [np.nan, 1.0]]),
        ("Q", np.eye(2) * 1j),
        ("R", np.eye(2)),
        ("R", [[0.0]]),
        ("R", [[-1.0]]),
        ("R", [[np.inf]]),
        ("R", "one"),
        ("B", np.ones((3, 1))),
        ("B", [[np.nan], [0.0]]),
        ("B", [[1j], [0.0]]),
        ("B", np.array([["x"], ["y"]])),
    ],
)
def test_linear_system_rejects_bad_input_naming_the_argument(name, value):
    args = dict(_GOOD)
    args[name] = value
    with pytest.raises(ValueError, match=rf"(^|: ){name}\b"):
        onlinekf.LinearSystem(args["A"], args["C"], args["Q"], args["R"], B=args["B"])


# ---------------------------------------------------------------------------
# simulate


def _system_with_input():
    A = np.array([[0.9, 0.2, 0.0], [-0.1, 0.8, 0.3], [0.0, 0.0, 0.5]])
    B = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    Q = np.array([[0.5, 0.1, 0.0], [0.1, 0.4, 0.0], [0.0, 0.0, 0.3]])
    R = np.array([[0.2, 0.05], [0.05, 0.1]])
    return A, B, C, Q, R


def test_simulate_seed_determinism_shape_and_dtype():
    s = onlinekf.paper_system()
    Y1 = s.simulate(500, seed=3)
    Y2 = s.simulate(500, seed=3)
    Y3 = s.simulate(500, seed=4)
    assert Y1.shape == (500, 1) and Y1.dtype == np.float64
    assert Y1.flags.c_contiguous
    assert np.array_equal(Y1, Y2)
    assert not np.any(Y1 == Y3)  # continuous noise: no coincidences
    assert np.all(np.isfinite(Y1))
    # A shorter run with the same seed is a prefix of the longer one.
    assert np.array_equal(s.simulate(100, seed=3), Y1[:100])
    # Default seed is 0.
    assert np.array_equal(s.simulate(50), s.simulate(50, seed=0))
    A, B, C, Q, R = _system_with_input()
    s2 = onlinekf.LinearSystem(A, C, Q, R, B=B)
    Y, X = s2.simulate(40, seed=1, return_states=True)
    assert Y.shape == (40, 2) and X.shape == (40, 3)
    assert Y.dtype == np.float64 and X.dtype == np.float64
    assert np.array_equal(Y, s2.simulate(40, seed=1))
    assert s2.simulate(0).shape == (0, 2)


def test_simulate_with_tiny_measurement_noise_gives_y_equal_C_x(paper):
    # v_k ~ N(0, 1e-12): each entry of y - C x has sd 1e-6.  Over 1000
    # samples, P(max |z| > 7 sd) < 1000 * 2.6e-12 ~ 3e-9.  The rounding error
    # of C x (|C x| < 1e6: the double integrator drifts) is < 1e-9, negligible.
    A, C, Q, _ = paper
    s = onlinekf.LinearSystem(A, C, Q, 1e-12 * np.eye(1))
    Y, X = s.simulate(1000, seed=9, return_states=True)
    assert np.abs(X).max() < 1e6
    V = Y - X @ C.T
    assert np.max(np.abs(V)) < 7e-6
    # ... and the noise is really there: the sample sd of 1000 N(0, 1e-12)
    # draws has relative sd ~ 1/sqrt(2 * 1000) = 0.022; a 6-sd band is +-14 %.
    assert 0.86e-6 < np.sqrt(np.mean(V**2)) < 1.14e-6


def _check_covariance(samples, sigma, label):
    """Sample covariance (known zero mean) within 6 sd entrywise.

    For N iid N(0, S) vectors, the (i, j) entry of X^T X / N has variance
    (S_ii S_jj + S_ij^2) / N.
    """
    N = samples.shape[0]
    S_hat = samples.T @ samples / N
    d = np.sqrt(np.diag(sigma))
    sd = np.sqrt((np.outer(d**2, d**2) + sigma**2) / N)
    assert np.all(np.abs(S_hat - sigma) <= 6 * sd), (label, S_hat, sigma)


def _check_zero_cross_covariance(a, b, var_a, var_b, label):
    N = a.shape[0]
    cross = a.T @ b / N
    sd = np.sqrt(np.outer(var_a, var_b) / N)
    assert np.all(np.abs(cross) <= 6 * sd), (label, cross)


def test_simulate_noises_have_the_model_covariances():
    # x_{k+1} = A x_k + B u_k + w_k, y_k = C x_k + v_k with w ~ N(0, Q),
    # v ~ N(0, R) independent: recover w and v from the returned states.
    A, B, C, Q, R = _system_with_input()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    N = 6000
    u = np.random.default_rng(0).standard_normal((N, 2))
    Y, X = s.simulate(N, seed=21, u=u, return_states=True)
    V = Y - X @ C.T
    W = X[1:] - X[:-1] @ A.T - u[:-1] @ B.T
    _check_covariance(V, R, "v")
    _check_covariance(W, Q, "w")
    _check_zero_cross_covariance(V[:-1], W, np.diag(R), np.diag(Q), "v-w")
    # Whiteness of w: lag-one cross covariance is zero.
    _check_zero_cross_covariance(W[:-1], W[1:], np.diag(Q), np.diag(Q), "w lag 1")


def test_simulate_initial_state_has_the_steady_state_covariance():
    # Assumption 3: x_0 ~ N(0, P), P from scipy's DARE.  2000 seeds.
    A, C, Q, R = paper_matrices()
    s = onlinekf.paper_system()
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    X0 = np.array([s.simulate(1, seed=seed, return_states=True)[1][0] for seed in range(2000)])
    _check_covariance(X0, P, "x0")
    # Mean zero: each coordinate's mean has sd sqrt(P_ii / N).
    assert np.all(np.abs(X0.mean(axis=0)) <= 6 * np.sqrt(np.diag(P) / 2000))


def test_simulate_input_response_is_the_deterministic_convolution():
    # Same seed => same noise; the difference between runs with and without
    # inputs is the noise-free response s_{k+1} = A s_k + B u_k, d_k = C s_k.
    A, B, C, Q, R = _system_with_input()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    N = 200
    u = np.random.default_rng(1).standard_normal((N, 2))
    Y0 = s.simulate(N, seed=5)
    Yu, Xu = s.simulate(N, seed=5, u=u, return_states=True)
    _, X0 = s.simulate(N, seed=5, return_states=True)
    state = np.zeros(3)
    D = np.zeros((N, 2))
    S = np.zeros((N, 3))
    for k in range(N):
        S[k] = state
        D[k] = C @ state
        state = A @ state + B @ u[k]
    np.testing.assert_allclose(Yu - Y0, D, rtol=0, atol=1e-11 * max(1.0, np.abs(D).max()))
    np.testing.assert_allclose(Xu - X0, S, rtol=0, atol=1e-11 * max(1.0, np.abs(S).max()))
    # u as a list, as F-ordered and as int gives the same as the float array.
    ui = np.round(3 * u)
    ref = s.simulate(N, seed=5, u=ui)
    assert np.array_equal(s.simulate(N, seed=5, u=ui.tolist()), ref)
    assert np.array_equal(s.simulate(N, seed=5, u=np.asfortranarray(ui)), ref)
    assert np.array_equal(s.simulate(N, seed=5, u=ui.astype(np.int64)), ref)
    # Zero inputs are the same as no inputs.
    assert np.array_equal(s.simulate(N, seed=5, u=np.zeros((N, 2))), Y0)


def test_simulate_rejects_bad_arguments():
    A, B, C, Q, R = _system_with_input()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(10, u=np.zeros((11, 2)))
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(10, u=np.zeros((9, 2)))
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(10, u=np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(10, u=np.zeros(10))  # q = 2: 1-D is not accepted
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(3, u=[[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"^u\b"):
        s.simulate(3, u=np.zeros((3, 2)) + 1j)
    with pytest.raises(ValueError, match=r"^u\b"):
        onlinekf.paper_system().simulate(3, u=np.zeros((3, 1)))  # no B
    with pytest.raises(ValueError, match=r"^n_steps\b"):
        s.simulate(-1)
    with pytest.raises(ValueError, match=r"^seed\b"):
        s.simulate(3, seed=-1)
    # For q = 1 a 1-D u of length n_steps is one input per step.
    s1 = onlinekf.LinearSystem(A, C, Q, R, B=B[:, 0])
    u = np.linspace(-1.0, 1.0, 10)
    assert np.array_equal(s1.simulate(10, seed=2, u=u), s1.simulate(10, seed=2, u=u[:, None]))


# ---------------------------------------------------------------------------
# SteadyStateKalmanFilter as a predictor


def test_kalman_predictions_match_numpy_recursion_with_inputs():
    # x^_{k+1} = A x^_k + B u_k + K (y_k - C x^_k), x^_0 = 0, y^_k = C x^_k,
    # with K from scipy's P.
    A, B, C, Q, R = _system_with_input()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    N = 300
    u = np.random.default_rng(2).standard_normal((N, 2))
    Y = s.simulate(N, seed=8, u=u)
    kf = onlinekf.SteadyStateKalmanFilter(s)
    xhat = np.zeros(3)
    got = np.zeros((N, 2))
    want = np.zeros((N, 2))
    for k in range(N):
        got[k] = kf.predict()
        want[k] = C @ xhat
        kf.update(Y[k], u[k])
        xhat = A @ xhat + B @ u[k] + K @ (Y[k] - C @ xhat)
    # The closed loop is stable, so the 1e-15 relative gain difference stays
    # at rounding level; 1e-10 relative to the data scale.
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.abs(Y).max())
    assert kf.n_observed == N


def test_kalman_predict_sequence_equals_streaming_and_reset():
    s = onlinekf.paper_system()
    Y = s.simulate(250, seed=12)
    kf = onlinekf.SteadyStateKalmanFilter(s)
    streamed = []
    for y in Y:
        p = kf.predict()
        assert p.shape == (1,) and p.dtype == np.float64
        streamed.append(p)
        kf.update(y)
    streamed = np.array(streamed)
    kf2 = onlinekf.SteadyStateKalmanFilter(s)
    batch = kf2.predict_sequence(Y)
    assert batch.shape == (250, 1)
    assert np.array_equal(batch, streamed)
    assert kf2.n_observed == 250
    # predict_sequence continues from the current state.
    kf3 = onlinekf.SteadyStateKalmanFilter(s)
    assert np.array_equal(np.vstack([kf3.predict_sequence(Y[:100]), kf3.predict_sequence(Y[100:])]), batch)
    # reset restarts from x^_0 = 0.
    kf2.reset()
    assert kf2.n_observed == 0
    assert np.array_equal(kf2.predict(), np.zeros(1))
    assert np.array_equal(kf2.predict_sequence(Y), batch)
    # 1-D input, a list and F-ordered give the same.
    assert np.array_equal(onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y[:, 0]), batch)
    assert np.array_equal(onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y.tolist()), batch)
    assert np.array_equal(onlinekf.SteadyStateKalmanFilter(s).predict_sequence(np.asfortranarray(Y)), batch)
    # The system property is the model.
    assert np.array_equal(kf.system.A, s.A)


def test_kalman_rejected_update_changes_nothing():
    A, B, C, Q, R = _system_with_input()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    Y = s.simulate(20, seed=4)
    kf = onlinekf.SteadyStateKalmanFilter(s)
    kf.predict_sequence(Y[:10])
    before = kf.predict()
    for bad_y, bad_u, name in (
        ([1.0, 2.0, 3.0], None, "y"),
        ([np.nan, 0.0], None, "y"),
        ([np.inf, 0.0], None, "y"),
        (["a", "b"], None, "y"),
        ([1j, 0.0], None, "y"),
        (Y[10], [1.0, 2.0, 3.0], "u"),
        (Y[10], [np.nan, 0.0], "u"),
    ):
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            kf.update(bad_y, bad_u)
        assert kf.n_observed == 10
        assert np.array_equal(kf.predict(), before)
    with pytest.raises(ValueError, match=r"^Y\b"):
        kf.predict_sequence(np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"^Y\b"):
        kf.predict_sequence([[0.0, np.nan]])
    assert kf.n_observed == 10


def test_kalman_innovations_are_white_with_covariance_R_bar():
    # With x_0 ~ N(0, P) and x^_0 = 0 the filter is in steady state from k = 0,
    # so e_k = y_k - y^_k are iid N(0, R_bar), R_bar = C P C^T + R (eq. 23).
    # N = 20000: the sample mean of e^2 has sd R_bar sqrt(2 / N) (0.01 R_bar),
    # the mean of e has sd sqrt(R_bar / N), the lag-1 autocorrelation has sd
    # 1 / sqrt(N).  6-sd bands.
    A, C, Q, R = paper_matrices()
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    Rbar = float((C @ P @ C.T + R)[0, 0])
    s = onlinekf.paper_system()
    N = 20000
    Y = s.simulate(N, seed=31)
    e = (Y - onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y))[:, 0]
    assert abs(np.mean(e**2) - Rbar) <= 6 * Rbar * np.sqrt(2 / N)
    assert abs(np.mean(e)) <= 6 * np.sqrt(Rbar / N)
    r1 = np.sum(e[1:] * e[:-1]) / np.sum(e**2)
    assert abs(r1) <= 6 / np.sqrt(N)
    # Sanity of the statistic's power: the raw observations are far from
    # white (the paper system has a double integrator).
    y = Y[:, 0]
    assert np.sum(y[1:] * y[:-1]) / np.sum(y**2) > 0.5
