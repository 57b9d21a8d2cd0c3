"""Per-object grasp labelling: candidates -> collision filter -> physics -> contacts -> ACRONYM file.

:func:`label_object` runs the whole chain for one mesh:

1. :func:`pcfgrasp.data.antipodal.sample_antipodal_grasps`: ``n_candidates`` antipodal poses that are
   collision-free at the open width (exact FCL test);
2. :func:`pcfgrasp.physics.shake.GraspSimulator`: the PyBullet shake test on ``n_verify`` of
   them (all by default), giving ``object_in_gripper``;
3. :func:`pcfgrasp.data.contacts.finger_contacts`: finger-pad ray contacts of the successful grasps;
4. :func:`pcfgrasp.data.acronym.write_acronym`: the verified grasps in the ACRONYM layout (plus
   ``grasps/contact_points`` and ``grasps/contact_valid``), written atomically.

Only verified grasps are written (unverified candidates have no label).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from pcfgrasp.data.acronym import write_acronym
from pcfgrasp.data.antipodal import AntipodalConfig, sample_antipodal_grasps
from pcfgrasp.data.contacts import finger_contacts
from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.physics.shake import GraspSimulator, ShakeTestConfig

__all__ = ["LabelConfig", "LabelResult", "label_object"]


@dataclass(frozen=True)
class LabelConfig:
    """Parameters of :func:`label_object`.

    Attributes:
        n_candidates: collision-free antipodal candidates to draw (ACRONYM: 2000 per object).
        n_verify: how many of them to shake-test (a random subset; ``None``: all). Physics is the slow
            step (see ``docs/labeller_agreement.md`` for grasps/s), so large data sets may verify fewer.
        min_success: top-up target: while fewer than this many verified grasps succeeded (with valid pad
            contacts), another batch of ``n_verify`` unverified candidates is tested ...
        max_verify: ... until this many were verified in all (``None``: no top-up). Objects with few
            good grasps (a laptop; ``docs/measurements.md``, section "Data generation") would otherwise be
            lost from the data.
        density: object density, kg/m^3 (ACRONYM: 150).
        friction: object friction coefficient (ACRONYM: 1.0).
        contact_max_distance: a pad ray must hit within this distance, metres (METHOD.md: 0.08).
        antipodal: candidate sampler parameters.
        shake: physics test parameters.
    """

    n_candidates: int = 2000
    n_verify: int | None = None
    min_success: int = 0
    max_verify: int | None = None
    density: float = 150.0
    friction: float = 1.0
    contact_max_distance: float = 0.08
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig)
    shake: ShakeTestConfig = field(default_factory=ShakeTestConfig)

    def __post_init__(self) -> None:
        if int(self.n_candidates) < 1:
            raise ValueError(f"n_candidates: expected >= 1, got {self.n_candidates}")
        if self.n_verify is not None and int(self.n_verify) < 1:
            raise ValueError(f"n_verify: expected >= 1 or None, got {self.n_verify}")
        ms = self.min_success
        if isinstance(ms, bool) or not isinstance(ms, int) or ms < 0:
            raise ValueError(f"min_success: expected a non-negative integer, got {self.min_success!r}")
        if self.max_verify is not None and int(self.max_verify) < 1:
            raise ValueError(f"max_verify: expected >= 1 or None, got {self.max_verify}")
        if not self.density > 0:
            raise ValueError(f"density: expected a positive density, got {self.density}")
        if not self.friction > 0:
            raise ValueError(f"friction: expected a positive coefficient, got {self.friction}")


@dataclass
class LabelResult:
    """What :func:`label_object` produced.

    Attributes:
        transforms: (N, 4, 4) verified grasp poses in the mesh frame.
        success: (N,) bool shake-test outcome.
        displacement: (N,) object motion in the hand during the test, metres (NaN if closing failed).
        contacts: (N, 2, 3) pad contacts (NaN where not valid).
        contact_valid: (N,) bool, successful grasp with both pad rays hitting within range.
        path: the written file, or ``None``.
        n_candidates: collision-free candidates drawn.
        seconds: wall-clock time per step (``sample``, ``physics``, ``contacts``, ``write``), s.
    """

    transforms: np.ndarray
    success: np.ndarray
    displacement: np.ndarray
    contacts: np.ndarray
    contact_valid: np.ndarray
    path: Path | None
    n_candidates: int
    seconds: dict[str, float]

    @property
    def physics_grasps_per_second(self) -> float:
        """Shake tests per second of the physics step."""
        t = self.seconds.get("physics", 0.0)
        return len(self.success) / t if t > 0 else float("nan")

    @property
    def candidates_per_second(self) -> float:
        """Collision-free candidates per second of the sampling step."""
        t = self.seconds.get("sample", 0.0)
        return self.n_candidates / t if t > 0 else float("nan")


def label_object(
    mesh: trimesh.Trimesh,
    config: LabelConfig | None = None,
    seed: int | np.random.Generator | None = 0,
    out_path: str | os.PathLike | None = None,
    mesh_file: str = "",
    scale: float = 1.0,
    progress: bool = False,
) -> LabelResult:
    """Label one object with physics-verified Panda grasps and write them in the ACRONYM layout.

    Args:
        mesh: the object in metres (the frame of the written grasps; gravity along its -z in the test).
        config: labelling parameters.
        seed: seed or Generator for the candidate sampling and the verified subset.
        out_path: ``.h5`` file to write (atomically); ``None`` writes nothing.
        mesh_file: value stored as ``object/file`` (path of the mesh relative to the data root).
        scale: value stored as ``object/scale`` (the factor from the stored mesh file's units to the
            metres of ``mesh``; 1.0 when the file holds ``mesh`` itself).
        progress: show a tqdm bar during the physics step.

    Returns:
        :class:`LabelResult`.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
    cfg = config or LabelConfig()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    cands = sample_antipodal_grasps(mesh, int(cfg.n_candidates), cfg.antipodal, rng)
    seconds["sample"] = time.perf_counter() - t
    transforms = cands.transforms
    rest = np.zeros(0, dtype=np.int64)
    if cfg.n_verify is not None and cfg.n_verify < len(transforms):
        pick = np.sort(rng.choice(len(transforms), size=int(cfg.n_verify), replace=False))
        rest = np.setdiff1d(np.arange(len(transforms)), pick)
        pool, transforms = transforms, transforms[pick]
    t = time.perf_counter()
    batches: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    fc_valid: list[np.ndarray] = []
    fc_points: list[np.ndarray] = []
    t_contacts = 0.0
    if len(transforms):
        with GraspSimulator(mesh, cfg.shake, cfg.density, cfg.friction) as sim:
            batch = transforms
            while True:
                res = sim.run_many(batch, MAX_OPENING, progress=progress)
                t0 = time.perf_counter()
                fc = finger_contacts(mesh, batch, cfg.contact_max_distance)
                t_contacts += time.perf_counter() - t0
                batches.append((batch, res.success, res.displacement))
                fc_valid.append(fc.valid)
                fc_points.append(fc.points)
                n_good = sum(int((b[1] & v).sum()) for b, v in zip(batches, fc_valid, strict=True))
                n_done = sum(len(b[0]) for b in batches)
                budget = 0 if cfg.max_verify is None else int(cfg.max_verify) - n_done
                if n_good >= cfg.min_success or budget <= 0 or len(rest) == 0:
                    break
                # top-up: the next batch of unverified candidates (a seeded random subset, kept in order)
                take = min(len(rest), budget, int(cfg.n_verify or len(rest)))
                extra = np.sort(rng.choice(len(rest), size=take, replace=False))
                batch = pool[rest[extra]]
                rest = np.delete(rest, extra)
        transforms = np.concatenate([b[0] for b in batches])
        success = np.concatenate([b[1] for b in batches])
        displacement = np.concatenate([b[2] for b in batches])
        valid = np.concatenate(fc_valid)
        points = np.concatenate(fc_points)
    else:
        success, displacement = np.zeros(0, dtype=bool), np.zeros(0)
        fc = finger_contacts(mesh, transforms, cfg.contact_max_distance)
        valid, points = fc.valid, fc.points
    seconds["physics"] = time.perf_counter() - t - t_contacts
    seconds["contacts"] = t_contacts
    contact_valid = success & valid
    contacts = points.copy()
    contacts[~contact_valid] = np.nan
    path = None
    if out_path is not None:
        t = time.perf_counter()
        path = write_acronym(
            out_path,
            transforms,
            success,
            mesh_file=mesh_file,
            scale=scale,
            density=cfg.density,
            friction=cfg.friction,
            mesh=mesh,
            contacts=contacts,
            contact_valid=contact_valid,
            qualities={"pcfgrasp_object_displacement": displacement},
        )
        seconds["write"] = time.perf_counter() - t
    return LabelResult(
        transforms=transforms,
        success=success,
        displacement=displacement,
        contacts=contacts,
        contact_valid=contact_valid,
        path=path,
        n_candidates=len(cands),
        seconds=seconds,
    )


def config_dict(config: LabelConfig) -> dict:
    """A JSON-friendly dict of a :class:`LabelConfig` (for logs and manifests)."""
    return asdict(config)
