#!/usr/bin/env python3
"""Dev probe behind the bar simulator's class boxes (lasesom-sim `default_regions`).

Generates a bar set from a JSON `BarConfig` with the `probe_regions` example, then
measures what the boxes do: the ambiguous fraction per class and 5-fold group-fold
kNN (k = 12) on the marker coordinates and on a 4-component PCA of them, under three
pose normalisations (translation, Kabsch onto the mean, end-marker frame).

    cargo build --release --example probe_regions -p lasesom-sim   # own target dir advised
    scripts/dev/probe_regions.py VARIANT SCALE [SEED]   # VARIANT: base (the first design), v1, v2

Measured 2026-12-17 at SCALE 0.5 (4,123 shapes): base 19.9 % ambiguous, marker kNN
0.81 (rigid); v1 4.4 %, 0.946; v2 4.1 %, 0.954 (rigid) / 0.968 (end frame), 4-component
PCA 0.820 (rigid) / 0.936 (end frame). The shipped boxes are v2 with the helix boxes
starting at 0.53 pi twist.
"""
import json, math, os, subprocess, sys
import numpy as np
from sklearn.decomposition import PCA
from sklearn.metrics import confusion_matrix
from sklearn.model_selection import StratifiedGroupKFold, cross_val_predict
from sklearn.neighbors import KNeighborsClassifier

D = math.pi / 180
PI = math.pi
EXE = os.environ.get("PROBE_EXE", "target/release/examples/probe_regions")


def region(c, a, s, t, lat=0.015, ver=0.015, yaw=6):
    return dict(compression=c, arch_tilt=[a[0] * D, a[1] * D], s_tilt=[s[0] * D, s[1] * D],
                twist=t, lateral=[-lat, lat], vertical=[-ver, ver], yaw=[-yaw * D, yaw * D])


VARIANTS = {
    "base": dict(R=[region([-0.01, 0.045], [-5, 5], [-17, 17], [-0.6, 0.6]),
                    region([0.02, 0.35], [-2, 15], [-17, 17], [-0.6, 0.6]),
                    region([0.02, 0.35], [-15, 2], [-17, 17], [-0.6, 0.6]),
                    region([0, 0.12], [-3, 3], [11, 38], [-0.6, 0.6]),
                    region([0, 0.12], [-3, 3], [-38, -11], [-0.6, 0.6]),
                    region([0.15, 0.40], [4, 12], [-5, 5], [0.45 * PI, 1.6 * PI]),
                    region([0.15, 0.40], [4, 12], [-5, 5], [-1.6 * PI, -0.45 * PI])],
                 th=dict(helix_twist=0.55 * PI, s_tilt=14 * D, arch_compression=0.03)),
    "v1": dict(R=[region([-0.01, 0.014], [-3, 3], [-8, 8], [-0.35, 0.35]),
                  region([0.01, 0.35], [2, 15], [-10, 10], [-0.35, 0.35]),
                  region([0.01, 0.35], [-15, -0.5], [-10, 10], [-0.35, 0.35]),
                  region([0, 0.08], [-3, 3], [12.5, 38], [-0.35, 0.35]),
                  region([0, 0.08], [-3, 3], [-38, -12.5], [-0.35, 0.35]),
                  region([0.15, 0.40], [4, 12], [-5, 5], [0.5 * PI, 1.6 * PI]),
                  region([0.15, 0.40], [4, 12], [-5, 5], [-1.6 * PI, -0.5 * PI])],
               th=dict(helix_twist=0.55 * PI, s_tilt=14 * D, arch_compression=0.012)),
    "v2": dict(R=[region([-0.01, 0.013], [-3, 3], [-6, 6], [-0.3, 0.3]),
                  region([0.01, 0.35], [2.5, 15], [-10, 10], [-0.25, 0.25]),
                  region([0.01, 0.35], [-15, -0.5], [-10, 10], [-0.25, 0.25]),
                  region([0, 0.08], [-3, 3], [13, 38], [-0.3, 0.3]),
                  region([0, 0.08], [-3, 3], [-38, -13], [-0.3, 0.3]),
                  region([0.15, 0.40], [4, 12], [-5, 5], [0.5 * PI, 1.6 * PI]),
                  region([0.15, 0.40], [4, 12], [-5, 5], [-1.6 * PI, -0.5 * PI])],
               th=dict(helix_twist=0.55 * PI, s_tilt=14 * D, arch_compression=0.012)),
}
COUNTS = [857, 1038, 1339, 1570, 1482, 1005, 957]


def kabsch(P, Q):
    U, _, Vt = np.linalg.svd(P.T @ Q)
    Dm = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    return Vt.T @ Dm @ U.T


def rigid(X):
    M = X[0]
    for _ in range(5):
        A = np.stack([x @ kabsch(x, M).T for x in X])
        M = A.mean(0)
    return A


def ends(X):
    out = []
    for x in X:
        e1 = x[-1] - x[0]
        e1 /= np.linalg.norm(e1)
        up = np.array([0, 0, 1.0])
        e3 = up - up @ e1 * e1
        e3 /= np.linalg.norm(e3)
        out.append(x @ np.stack([e1, np.cross(e3, e1), e3]).T)
    return np.array(out)


def analyse(d):
    X = np.load(d + "/shapes.npy")
    y = np.load(d + "/labels.npy").astype(int)
    g = np.load(d + "/groups.npy").astype(int)
    amb = np.load(d + "/ambiguous.npy")
    print(f"n={len(y)} ambiguous={amb.mean():.3f} labels={np.bincount(y, minlength=7)} "
          f"ambiguous per class={[int(amb[y == c].sum()) for c in range(7)]}")
    X = X - X.mean(1, keepdims=True)
    cv = StratifiedGroupKFold(5)
    for name, A in [("translation", X), ("rigid", rigid(X)), ("ends", ends(X))]:
        F = A.reshape(len(A), -1)
        p = cross_val_predict(KNeighborsClassifier(12), F, y, groups=g, cv=cv)
        Z = PCA(4).fit_transform(F)
        p4 = cross_val_predict(KNeighborsClassifier(12), Z, y, groups=g, cv=cv)
        print(f"{name:12} markers kNN {(p == y).mean():.3f}  4-component PCA kNN {(p4 == y).mean():.3f}")
        print(confusion_matrix(y, p))


def main():
    variant, scale = sys.argv[1], float(sys.argv[2])
    seed = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    v = VARIANTS[variant]
    out = f"target/probe_{variant}"
    os.makedirs(out, exist_ok=True)
    cfg = dict(counts=[round(c * scale) for c in COUNTS], regions=v["R"], thresholds=v["th"], seed=seed)
    with open(out + "/config.json", "w") as f:
        json.dump(cfg, f)
    subprocess.run([EXE, out + "/config.json", out], check=True)
    analyse(out)


if __name__ == "__main__":
    main()
