"""Writes tests/fixtures/group_folds.npz: scikit-learn's StratifiedGroupKFold
(shuffle=False) test folds on seeded label/group layouts, the oracle of
lasesom-planning's `stratified_group_folds` (crates/lasesom-planning/tests/group_folds.rs).

Usage: python scripts/gen_group_folds_fixture.py [OUT.npz]   (needs numpy, scikit-learn)

Cases (arrays `<case>_labels`, `<case>_groups`, `<case>_folds`, `<case>_splits`):
  chains  -- the bundled bar layout: chains of 40 consecutive samples of one class,
             7 classes of unequal size (the last chain of a class may be short);
  mixed   -- groups that hold several classes (episodes through transitions), 9 classes;
  uneven  -- group sizes 1..60, 4 classes, group ids not contiguous and negative.
"""
import sys

import numpy as np
from sklearn.model_selection import StratifiedGroupKFold


def folds_of(labels, groups, n_splits):
    out = np.full(len(labels), -1, dtype=np.int64)
    cv = StratifiedGroupKFold(n_splits=n_splits, shuffle=False)
    for f, (_, test) in enumerate(cv.split(np.zeros(len(labels)), labels, groups)):
        out[test] = f
    assert (out >= 0).all()
    return out


def chains(rng):
    sizes = rng.integers(150, 420, size=7)
    labels, groups, g = [], [], 0
    for c, n in enumerate(sizes):
        for start in range(0, n, 40):
            m = min(40, n - start)
            labels += [c] * m
            groups += [g] * m
            g += 1
    return np.array(labels), np.array(groups)


def mixed(rng):
    labels, groups = [], []
    for g in range(120):
        n = int(rng.integers(5, 30))
        cls = rng.choice(9, size=int(rng.integers(1, 4)), replace=False)
        labels += list(rng.choice(cls, size=n))
        groups += [g] * n
    return np.array(labels), np.array(groups)


def uneven(rng):
    labels, groups = [], []
    ids = rng.permutation(np.arange(-300, 300, 7))[:70]
    for g in ids:
        n = int(rng.integers(1, 61))
        labels += list(rng.choice(4, size=n, p=[0.4, 0.3, 0.2, 0.1]))
        groups += [int(g)] * n
    order = rng.permutation(len(labels))  # samples of a group need not be adjacent
    return np.array(labels)[order], np.array(groups)[order]


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/group_folds.npz"
    rng = np.random.default_rng(20261217)
    arrays = {}
    for name, make, splits in [("chains", chains, 5), ("mixed", mixed, 5), ("uneven", uneven, 4)]:
        labels, groups = make(rng)
        arrays[f"{name}_labels"] = labels.astype(np.int64)
        arrays[f"{name}_groups"] = groups.astype(np.int64)
        arrays[f"{name}_folds"] = folds_of(labels, groups, splits)
        arrays[f"{name}_splits"] = np.array([splits], dtype=np.int64)
    np.savez_compressed(out, **arrays)
    print(f"wrote {out}: " + ", ".join(f"{k} {v.shape}" for k, v in arrays.items() if k.endswith("_labels")))


if __name__ == "__main__":
    main()
