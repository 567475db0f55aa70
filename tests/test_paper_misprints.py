"""What in the paper holds and what is misprinted, each shown by a number (docs/paper-notes.md).

Lazarević (2005), FME Transactions 33, section 4 and Appendix A; the truth is ``paper_truth``.
"""

from __future__ import annotations

import numpy as np
import pytest

import paper_truth as pt

#: The entries of eqs 93-95 that do not match the derivative of eq 89, as (row, column) from 1.
MISPRINTED = {(1, 1), (1, 4), (2, 2), (2, 3)}


def _skew(e: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])


def rodrigues(e: np.ndarray, angle: float) -> np.ndarray:
    """A = I + [e^d]^2 (1 - cos q) + [e^d] sin q (eqs 75, 78, 81, 84 with the square of the skew matrix)."""
    d = _skew(e)
    return np.eye(3) + d @ d * (1 - np.cos(angle)) + d * np.sin(angle)


def test_rodrigues_matrices_are_eqs77_80_83_86_and_their_chain_is_eq89():
    axes = [np.array(a, float) for a in ((0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 0, 1))]  # Table 1, e_i
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, (50, 4)):
        c, s = np.cos(q), np.sin(q)
        printed = [np.array([[c[0], -s[0], 0], [s[0], c[0], 0], [0, 0, 1]]),   # eq 77
                   np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]]),   # eq 80
                   np.array([[1, 0, 0], [0, c[2], -s[2]], [0, s[2], c[2]]]),   # eq 83
                   np.array([[c[3], -s[3], 0], [s[3], c[3], 0], [0, 0, 1]])]   # eq 86
        chain, tip = np.eye(3), np.zeros(3)
        for e, angle, mat, rho in zip(axes, q, printed, ((0, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0))):
            np.testing.assert_allclose(rodrigues(e, angle), mat, atol=1e-15)
            chain = chain @ mat  # eq 87
            tip = tip + chain @ np.array(rho, float)  # eq 88
        np.testing.assert_allclose(tip, pt.tip(q), atol=1e-14)


def test_rodrigues_needs_the_square_not_an_inverse_square():
    """The transcription prints [e^d]^-2; a 3x3 skew matrix is singular, so only its square fits."""
    for e in np.eye(3):
        assert abs(np.linalg.det(_skew(e))) == 0.0
        assert np.linalg.matrix_rank(_skew(e)) == 2


def test_eqs93_95_misprint_j11_j14_j22_j23_and_nothing_else():
    rng = np.random.default_rng(1)
    worst = np.zeros((3, 4))
    for q in rng.uniform(-np.pi, np.pi, (200, 4)):
        worst = np.maximum(worst, np.abs(pt.printed_jacobian(q) - pt.jacobian(q)))
    for i in range(3):
        for j in range(4):
            if (i + 1, j + 1) in MISPRINTED:
                assert worst[i, j] > 0.5, (i + 1, j + 1, worst[i, j])
            else:
                assert worst[i, j] < 1e-14, (i + 1, j + 1, worst[i, j])


def test_printed_j23_has_the_wrong_sign_at_q0():
    assert pt.printed_jacobian(np.zeros(4))[1, 2] == 1.0
    assert pt.jacobian(np.zeros(4))[1, 2] == -1.0


def test_eq96_a22_is_not_the_thin_rod_value():
    """Thin rods of 1 kg, 1 m give diag a(0) = (8/3, 5/3, 4/3, 1/3); eq 96 prints 49/12 for a22."""
    np.testing.assert_allclose(np.diag(pt.thin_rod_s()), [8 / 3, 5 / 3, 4 / 3, 1 / 3], atol=1e-15)
    agree = [0, 2, 3]
    np.testing.assert_allclose(np.diag(pt.S_EQ96)[agree], np.diag(pt.thin_rod_s())[agree], atol=1e-15)
    assert pt.S_EQ96[1, 1] - pt.thin_rod_s()[1, 1] == pytest.approx(49 / 12 - 5 / 3)  # 29/12 kg m^2 too much


def test_eq97_is_w_wT_plus_the_printed_s():
    np.testing.assert_allclose(pt.synergy_w(pt.S_EQ96), pt.W_EQ97, atol=1e-15)


def test_eq52_printed_second_term_is_zero():
    """Eq 52 (and A9) multiply by I - J J_W^PI, which is the 3x3 zero for a full-rank J: as printed,
    eq 52 is its first term only. The term it misses is measured in test_criteria_truth."""
    rng = np.random.default_rng(2)
    weight = pt.synergy_w(pt.S_EQ96)
    for q in rng.uniform(-np.pi, np.pi, (50, 4)):
        jac = pt.jacobian(q)
        np.testing.assert_allclose(np.eye(3) - jac @ pt.pinv_w(jac, weight), 0.0, atol=1e-9)
        # The null-space projector that the derivative needs instead has rank n - m = 1.
        assert np.linalg.matrix_rank(np.eye(4) - pt.pinv_w(jac, weight) @ jac, tol=1e-9) == 1


def test_appendix_a_inverse_cannot_exist():
    """Eqs A1-A8 use (J^T W J)^-1. With J 3x4 and W 4x4 the product is not even defined, and any
    4x4 of the form J^T X J (X 3x3) has rank 3: no inverse, whatever was meant."""
    rng = np.random.default_rng(3)
    weight = pt.synergy_w(pt.S_EQ96)
    for q in rng.uniform(-np.pi, np.pi, (50, 4)):
        jac = pt.jacobian(q)
        with pytest.raises(ValueError):
            jac.T @ weight @ jac
        inner = np.linalg.inv(jac @ np.linalg.solve(weight, jac.T))  # any SPD 3x3 X
        eig = np.linalg.eigvalsh(jac.T @ inner @ jac)
        assert abs(eig[0]) < 1e-12 * eig[-1], eig


def _eq64_abs_term(qd: np.ndarray, torque: np.ndarray, w: np.ndarray) -> float:
    return abs(np.sum(w * qd * torque))


def test_eq70_gradient_of_the_power_term_is_one_scalar_sign():
    """d/dQ |sum_a w_a qd_a Q_a| = sgn(sum_a w_a qd_a Q_a) (w * qd), one sign of the weighted power;
    eq 70 writes sgn(qd) sgn(Q_u) qd, which read entry by entry is |qd| sgn(Q), a different vector."""
    rng = np.random.default_rng(4)
    h, differs = 1e-7, 0
    for _ in range(50):
        qd, torque, w = rng.normal(size=4), rng.normal(size=4), rng.uniform(0.5, 2.0, 4)
        fd = np.array([(_eq64_abs_term(qd, torque + e, w) - _eq64_abs_term(qd, torque - e, w)) / (2 * h)
                       for e in np.eye(4) * h])
        np.testing.assert_allclose(fd, np.sign(np.sum(w * qd * torque)) * w * qd, atol=1e-6)
        differs += np.abs(fd - np.sign(qd) * np.sign(torque) * qd).max() > 1e-3
    assert differs > 40, differs


def test_corrected_entries_are_the_derivatives_of_eq89():
    """The four entries as docs/paper-notes.md corrects them."""
    rng = np.random.default_rng(5)
    for q in rng.uniform(-np.pi, np.pi, (50, 4)):
        s1, s2, s3, s4 = np.sin(q)
        c1, c2, c3, c4 = np.cos(q)
        jac = pt.jacobian(q)
        corrected = {
            (0, 0): c1 * (s3 - 1) - s1 * s2 * c3 - s1 * c4 * c2 - s1 * s2 * s3 * s4 - s4 * c1 * c3,  # c4, not c1
            (0, 3): -c1 * c2 * s4 + c1 * s2 * s3 * c4 - s1 * c3 * c4,  # the middle term is missing
            (1, 1): s1 * (c2 * c3 - s2 * c4 + s4 * c2 * s3),  # s4 is missing
            (1, 2): -c1 * (c3 + s3 * s4) + s1 * s2 * (s4 * c3 - s3),  # two signs and an s4
        }
        for (i, j), value in corrected.items():
            assert abs(jac[i, j] - value) < 1e-14, (i + 1, j + 1)


def test_every_test_the_notes_cite_exists():
    """docs/paper-notes.md backs each statement with ``tests/file.py::test`` (or ``::test`` for the
    file named just before): each one must be a test function of that file."""
    from pathlib import Path
    import re

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "paper-notes.md").read_text()
    cited, current = [], None
    for file, name in re.findall(r"`(tests/\w+\.py)?::(\w+)`", text):
        current = file or current
        cited.append((current, name))
    assert len(cited) > 20, cited
    for file, name in cited:
        source = (root / file).read_text()
        assert re.search(rf"^def {name}\(", source, re.M), f"{file}::{name} is cited but not defined"
