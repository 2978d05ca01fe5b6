"""SMPL-H body model loader (the npz layout EgoAllo reads), reduced to what roshi needs: the shaped
rest pose, its first 22 joints, and a `Skeleton` with EgoAllo's central pupil frame.

The model file cannot be shipped (SMPL-H needs a registration at mano.is.tue.mpg.de); users give
its path. Keys read (`np.load(path, allow_pickle=False)`; other keys are ignored):

| key | shape | meaning |
|---|---|---|
| `v_template` | (V, 3) | template vertices, metres, canonical frame (x left, y up, z forward) |
| `shapedirs` | (V, 3, B) | shape blend shapes, B >= 16 (the first 16 are used) |
| `J_regressor` | (J, V) | joint regressor, J >= 22 (52 for SMPL-H: 22 body + 30 hand joints) |
| `kintree_table` | (2, J) | row 0: parent of each joint (root: any value); first 22 = SMPL parents |
| `weights` | (V, J) | skinning weights |
| `posedirs` | (V, 3, P) | pose blend shapes |
| `f` | (F, 3) | triangle vertex indices |

Shaped rest vertices `v = v_template + shapedirs[..., :16] @ betas`; rest joints
`J_regressor @ v` (joints 0..21 kept). EgoAllo's CPF: the eye midpoint, mean of vertices
6260/6262 (right eye) and 2800/2802 (left eye), with the head joint's orientation (identity in the
rest pose): `T_head_cpf = [1, 0, 0, 0, cpf − joint 15]`. Height: the shaped rest vertices' y
extent (floor to the top of the head).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from roshi_engine.body.skeleton import NUM_BETAS, Skeleton
from roshi_engine.body.topology import HEAD, NUM_JOINTS, PARENTS
from roshi_engine.errors import InputFileError

__all__ = ["SMPLH_KEYS", "CPF_VERTICES", "SmplhModel"]

SMPLH_KEYS: tuple[str, ...] = ("f", "J_regressor", "kintree_table", "weights", "posedirs",
                               "v_template", "shapedirs")
"""Keys an SMPL-H npz must have (EgoAllo's `SmplhModel.load`)."""
CPF_VERTICES: tuple[int, ...] = (6260, 6262, 2800, 2802)
"""Vertices whose mean is the CPF (right eye 6260/6262, left eye 2800/2802)."""


@dataclass(frozen=True, eq=False)
class SmplhModel:
    """The arrays of an SMPL-H model file (module docstring for shapes)."""

    v_template: np.ndarray
    shapedirs: np.ndarray
    """(V, 3, 16): only the first 16 shape directions are kept."""
    J_regressor: np.ndarray
    parents: np.ndarray
    """(J,) int64 parent index of each joint (-1 for the root)."""
    weights: np.ndarray
    posedirs: np.ndarray
    faces: np.ndarray
    path: str = ""

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.J_regressor.shape[0])

    @classmethod
    def load(cls, path: str | Path) -> SmplhModel:
        """Read an SMPL-H npz; a missing key, a wrong shape, or a file that needs pickle raises
        `InputFileError` naming the file and the key."""
        path = Path(path)
        try:
            data = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise InputFileError("missing (no such SMPL-H model file)", path=path,
                                 hint="download SMPL-H (mano.is.tue.mpg.de) and give the "
                                      "path of its npz") from None
        except (OSError, ValueError) as e:
            raise InputFileError(f"is not a readable npz file ({e})", path=path) from None
        if not hasattr(data, "files"):
            raise InputFileError("is a single .npy array, not an SMPL-H npz archive", path=path)
        with data:
            arrays: dict[str, np.ndarray] = {}
            for key in SMPLH_KEYS:
                if key not in data.files:
                    raise InputFileError("missing key of an SMPL-H model", path=path, field=key)
                try:
                    arrays[key] = np.asarray(data[key])
                except ValueError as e:  # object array: would need pickle
                    raise InputFileError(f"cannot be read without pickle ({e})", path=path,
                                         field=key) from None
        return cls._from_arrays(arrays, path)

    @classmethod
    def _from_arrays(cls, a: dict[str, np.ndarray], path: Path) -> SmplhModel:
        def bad(key: str, what: str) -> InputFileError:
            return InputFileError(f"has shape {a[key].shape}, expected {what}", path=path,
                                  field=key)

        for key in SMPLH_KEYS:
            if a[key].dtype.kind not in "fiu":
                raise InputFileError(f"must be numeric, not {a[key].dtype}", path=path, field=key)
        v = a["v_template"]
        if v.ndim != 2 or v.shape[1] != 3:
            raise bad("v_template", "(V, 3)")
        V = v.shape[0]
        if V <= max(CPF_VERTICES):
            raise bad("v_template", f"(V, 3) with V > {max(CPF_VERTICES)} (SMPL-H has 6890)")
        sd = a["shapedirs"]
        if sd.ndim != 3 or sd.shape[:2] != (V, 3) or sd.shape[2] < NUM_BETAS:
            raise bad("shapedirs", f"({V}, 3, B) with B >= {NUM_BETAS}")
        Jr = a["J_regressor"]
        if Jr.ndim != 2 or Jr.shape[1] != V or Jr.shape[0] < NUM_JOINTS:
            raise bad("J_regressor", f"(J, {V}) with J >= {NUM_JOINTS}")
        J = Jr.shape[0]
        kt = a["kintree_table"]
        if kt.ndim != 2 or kt.shape != (2, J):
            raise bad("kintree_table", f"(2, {J})")
        parents = kt[0].astype(np.int64)
        parents[0] = -1
        if tuple(parents[:NUM_JOINTS].tolist()) != PARENTS:
            raise InputFileError("parents of the first 22 joints are not the SMPL tree "
                                 f"{list(PARENTS)}", path=path, field="kintree_table")
        w = a["weights"]
        if w.shape != (V, J):
            raise bad("weights", f"({V}, {J})")
        pd = a["posedirs"]
        if pd.ndim != 3 or pd.shape[:2] != (V, 3):
            raise bad("posedirs", f"({V}, 3, P)")
        f = a["f"]
        if f.ndim != 2 or f.shape[1] != 3:
            raise bad("f", "(F, 3)")
        return cls(v_template=v.astype(np.float64),
                   shapedirs=sd[:, :, :NUM_BETAS].astype(np.float64),
                   J_regressor=Jr.astype(np.float64), parents=parents,
                   weights=w.astype(np.float64), posedirs=pd.astype(np.float64),
                   faces=f.astype(np.int64), path=str(path))

    # ----------------------------------------------------------------------------------------

    def _betas(self, betas: npt.ArrayLike | None) -> np.ndarray:
        b = np.zeros(NUM_BETAS) if betas is None else np.asarray(betas, np.float64).reshape(-1)
        if b.size > NUM_BETAS or not np.all(np.isfinite(b)):
            raise ValueError(f"betas must be at most {NUM_BETAS} finite numbers, got {b.size}")
        return np.concatenate([b, np.zeros(NUM_BETAS - b.size)])

    def vertices_rest(self, betas: npt.ArrayLike | None = None) -> np.ndarray:
        """(V, 3) shaped rest-pose vertices `v_template + shapedirs @ betas` (metres)."""
        return self.v_template + self.shapedirs @ self._betas(betas)

    def joints_rest(self, betas: npt.ArrayLike | None = None) -> np.ndarray:
        """(22, 3) rest-pose body joints `J_regressor @ vertices_rest(betas)`, first 22."""
        return (self.J_regressor[:NUM_JOINTS] @ self.vertices_rest(betas))

    def cpf_rest(self, betas: npt.ArrayLike | None = None) -> np.ndarray:
        """(3,) rest-pose CPF position: mean of `CPF_VERTICES` of the shaped vertices."""
        return self.vertices_rest(betas)[list(CPF_VERTICES)].mean(axis=0)

    def skeleton(self, betas: npt.ArrayLike | None = None) -> Skeleton:
        """The `Skeleton` of this body shape: offsets from the rest joints, EgoAllo's
        `T_head_cpf` (identity rotation, eye midpoint − head joint), height from the vertices,
        source "smplh"."""
        b = self._betas(betas)
        v = self.vertices_rest(b)
        J = self.J_regressor[:NUM_JOINTS] @ v
        off = np.zeros((NUM_JOINTS, 3))
        for j in range(1, NUM_JOINTS):
            off[j] = J[j] - J[PARENTS[j]]
        cpf = v[list(CPF_VERTICES)].mean(axis=0)
        T_head_cpf = np.concatenate([[1.0, 0.0, 0.0, 0.0], cpf - J[HEAD]])
        height = float(v[:, 1].max() - v[:, 1].min())
        return Skeleton(offsets_m=off, betas=b, T_head_cpf=T_head_cpf, height_m=height,
                        source="smplh")
