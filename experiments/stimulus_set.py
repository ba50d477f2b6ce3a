"""Building the validation study's noisy meshes from its stimulus list (paper §5.1).

For every (reference, noise level, direction) of the list, the JND-modulated noise is generated
(light-independent JND, as the paper does for an interactive study, under the protocol display
seen from the list's viewing distance), then the uniform and roughness noises of the same level
are scaled so that the JND mesh has the largest MRMS (:func:`jnd.noise.match_mrms`).  Signs and
directions come from one seed, the same for the three methods.  Each stimulus is written where
the list says, with its recipe in a PLY header comment (``jndlab-stimulus {...}``: method, level,
direction, seed, the reference's SHA-256, the display, the MRMS samples, the orientation).  A group
whose files all exist is kept as it is (never regenerated or replaced) and its MRMS measured, if
every file is a noisy copy of its reference (its vertex count and faces) made with this run's
recipe; a group with only some of its files is refused, since its matched noises would then be
matched to another run's JND noise.  The list is written out again with its ``mrms`` column filled in.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jnd.display import Display
from jnd.errors import JndlabError
from jnd.mesh import load_mesh

from .outputs import atomic_write_text, ply_comments, write_values
from .protocol import file_sha256, load_stimulus_list

NOISE_METHODS = ("jnd", "uniform", "roughness")


@dataclass(frozen=True)
class BuiltStimulus:
    stimulus: str
    written: bool
    mrms: float
    beta: float | None
    fmpd: float = float("nan")  # FMPD (Wang et al. 2012, jnd.fmpd) against the reference


def build_stimulus_set(list_path, output_list, *, seed: int = 1, display: Display | None = None,
                       n_samples: int = 200_000, overwrite_list: bool = False, say=print,
                       orient: bool = True) -> list[BuiltStimulus]:
    """Generate the missing stimuli of a stimulus list and write the list with MRMS filled in.

    Parameters
    ----------
    list_path : path
        A stimulus list (:func:`experiments.protocol.load_stimulus_list`).
    output_list : path
        Where to write the completed list, in the folder of ``list_path`` (its paths are relative to
        it); it may be ``list_path`` itself only with ``overwrite_list``.
    seed : int
        Seed of the noise signs and directions.
    display : Display, optional
        Display and observer distance of the study (default: the paper's 23-inch screen at 50 cm).
    orient : bool
        Orient the reference meshes on load (:func:`jnd.mesh.load_mesh`); ``False`` keeps their winding.
    """
    from jnd.fmpd import FmpdReference
    from jnd.mrms import MrmsReference
    from jnd.profiler import Profiler

    list_path, output_list = Path(list_path), Path(output_list)
    entries = _checked_entries(list_path, output_list, overwrite_list=overwrite_list)
    display = display or Display()
    groups: dict[Path, list] = {}
    for e in entries:
        groups.setdefault(Path(e.reference_path).resolve(), []).append(e)
    settings = {"seed": int(seed), "display": display.to_dict(), "n_samples": int(n_samples), "orient": bool(orient)}
    recipes = {e.stimulus: recipe(e, reference_sha256=file_sha256(ref), **settings)
               for ref, group in groups.items() for e in group}
    # Everything that can be refused is refused before anything is written.
    finished = _finished_groups(list_path, groups, recipes)
    built: dict[str, BuiltStimulus] = {}
    for ref_path, group in groups.items():
        start = time.perf_counter()
        mesh = load_mesh(ref_path, orient=orient)
        profiler = Profiler(mesh, display=display)
        reference = MrmsReference(mesh, n_samples=n_samples, seed=0)
        fmpd_reference = FmpdReference(mesh)
        for level, direction, todo in _by_level_and_direction(group):
            if (ref_path, level, direction) in finished:  # a finished group: keep its meshes, measure them
                built.update(_measure_existing(list_path, todo, reference, fmpd_reference))
            else:
                built.update(_generate(mesh, todo, level=level, direction=direction, seed=seed, profiler=profiler,
                                       reference=reference, fmpd_reference=fmpd_reference, recipes=recipes))
        if mesh.orientation.describe():
            say(f"{ref_path.name}: {mesh.orientation.describe()}")
        say(f"{ref_path.name}: {len(group)} stimuli ({sum(built[e.stimulus].written for e in group)} written) "
            f"in {time.perf_counter() - start:.1f} s")
    _write_list(list_path, output_list, built, overwrite=overwrite_list)
    return [built[e.stimulus] for e in entries]


def _checked_entries(list_path: Path, output_list: Path, *, overwrite_list: bool) -> list:
    """The list's entries, each checked (method, direction, stimulus path, level > 0), and the output list's path."""
    if output_list.exists() and not overwrite_list:
        raise JndlabError(f"{output_list}: already exists (pass --overwrite to replace the list)")
    if output_list.resolve().parent != list_path.resolve().parent:
        raise JndlabError(f"{output_list}: must be in the folder of {list_path} (its mesh paths are relative to it)")
    entries = load_stimulus_list(list_path)
    folder = list_path.resolve().parent
    for e in entries:
        if e.noise_method not in NOISE_METHODS:
            raise JndlabError(f"{list_path}: line {e.line}: noise_method {e.noise_method!r} (expected {', '.join(NOISE_METHODS)})")
        if e.direction not in ("normal", "random"):
            raise JndlabError(f"{list_path}: line {e.line}: direction {e.direction!r} (expected normal or random)")
        _check_stimulus_path(list_path, folder, e)
        if not e.noise_level > 0:
            raise JndlabError(f"{list_path}: line {e.line}: noise_level {e.noise_level:g}: must be > 0 (at level 0 the "
                              f"stimulus {e.stimulus} would be identical to its reference)")
    return entries


def _by_level_and_direction(group: list):
    """``(level, direction, entries)`` of one reference's entries, in sorted order: one noise each."""
    for level, direction in sorted({(e.noise_level, e.direction) for e in group}):
        yield level, direction, [e for e in group if (e.noise_level, e.direction) == (level, direction)]


#: The PLY header comment that carries a stimulus's recipe (:func:`recipe`).
RECIPE_COMMENT = "jndlab-stimulus "


def recipe(entry, *, reference_sha256: str, seed: int, display: dict, n_samples: int, orient: bool) -> dict:
    """What makes a stimulus: its list entry's noise, the reference's bytes and the run's settings."""
    return {"noise_method": entry.noise_method, "noise_level": float(entry.noise_level), "direction": entry.direction,
            "seed": seed, "reference_sha256": reference_sha256, "display": display, "n_samples": n_samples,
            "orient": orient}


def _recipe_of(path) -> dict | None:
    for c in ply_comments(path):
        if c.startswith(RECIPE_COMMENT):
            try:
                return json.loads(c[len(RECIPE_COMMENT):])
            except ValueError:
                return None
    return None


def _check_recipe(list_path: Path, entry, wanted: dict) -> None:
    """A kept stimulus must have been made with this run's recipe (a changed seed, level, display, sample count or
    reference would otherwise keep meshes the list no longer describes)."""
    found = _recipe_of(entry.stimulus_path)
    if found is None:
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {entry.stimulus} exists without a jndlab-stimulus "
                          "recipe (made by another tool or an older jndlab); remove its group's files and rerun")
    differ = [k for k in wanted if found.get(k) != json.loads(json.dumps(wanted[k]))]
    if differ:
        k = differ[0]
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {entry.stimulus} was made with {k}={found.get(k)!r}, "
                          f"this run has {wanted[k]!r}; remove its group's files and rerun, or rerun with the settings "
                          "it was made with")


def _finished_groups(list_path: Path, groups: dict, recipes: dict) -> set:
    """The ``(reference, level, direction)`` whose stimuli all exist; a group with only some of them is
    refused, as is an existing stimulus that is not a mesh, is the reference itself, is not a noisy copy
    of it, or was made with another recipe."""
    finished: set = set()
    for ref_path, group in groups.items():
        for level, direction, todo in _by_level_and_direction(group):
            exist = [Path(e.stimulus_path).exists() for e in todo]
            if any(exist) and not all(exist):
                # The matched noises must be matched to *this* JND noise: never mix meshes of two runs.
                have = next(e for e, x in zip(todo, exist) if x)
                raise JndlabError(f"{list_path}: line {have.line}: {have.stimulus} exists but other stimuli of "
                                  f"{Path(have.reference).name}, level {level:g}, {direction} do not; remove the "
                                  "existing ones of that group (or make the missing ones with the same seed) and rerun")
            if all(exist):
                finished.add((ref_path, level, direction))
                ref_mesh = load_mesh(ref_path)
                for e in todo:
                    _check_not_the_reference(list_path, e, load_mesh(e.stimulus_path), ref_mesh)
                    _check_recipe(list_path, e, recipes[e.stimulus])
    return finished


def _measure_existing(list_path: Path, todo: list, reference, fmpd_reference) -> dict:
    """A finished group's stimuli, kept as they are: their MRMS and FMPD against the reference."""
    built = {}
    for e in todo:
        stimulus = load_mesh(e.stimulus_path)
        value = reference.mrms(stimulus).mrms
        if not value > 0:
            raise JndlabError(f"{list_path}: line {e.line}: stimulus {e.stimulus} is identical to its "
                              f"reference {e.reference} (MRMS 0): a validation stimulus must differ from it")
        built[e.stimulus] = BuiltStimulus(e.stimulus, False, value, None, fmpd_reference.distance(stimulus))
    return built


def _generate(mesh, todo: list, *, level: float, direction: str, seed: int, profiler, reference,
              fmpd_reference, recipes: dict) -> dict:
    """One group's stimuli: the JND noise at ``level``, the other methods matched to its MRMS; each written."""
    from jnd.noise import NoiseOptions, add_noise, match_mrms

    jnd_opts = NoiseOptions(method="jnd", level=level, direction=direction, seed=seed)
    jnd_noise = add_noise(mesh, options=jnd_opts, profiler=profiler)
    jnd_m = reference.mrms(jnd_noise.mesh)
    built = {}
    for e in todo:
        path = Path(e.stimulus_path)
        if e.noise_method == "jnd":
            noise, value = jnd_noise, jnd_m.mrms
        else:
            mr = match_mrms(mesh, e.noise_method, jnd_options=jnd_opts, profiler=profiler,
                            jnd_noise=jnd_noise, reference=reference, jnd_mrms=jnd_m)
            noise, value = mr.noise, mr.mrms.mrms
        path.parent.mkdir(parents=True, exist_ok=True)
        comment = RECIPE_COMMENT + json.dumps(recipes[e.stimulus], separators=(",", ":"), sort_keys=True)
        write_values(path, noise.mesh, {"magnitude": noise.magnitude}, comments=(comment,))
        built[e.stimulus] = BuiltStimulus(e.stimulus, True, value, noise.options.level,
                                          fmpd_reference.distance(noise.mesh))
    return built


#: Mesh files a stimulus may be written as (the noisy mesh with a per-vertex 'magnitude' property).
STIMULUS_SUFFIXES = (".ply",)


def _check_stimulus_path(list_path: Path, folder: Path, entry) -> None:
    """A stimulus is written inside the list's folder, as a PLY mesh; refuse anything else before writing."""
    text = entry.stimulus
    if Path(text).is_absolute():
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {text!r} is an absolute path; stimuli are "
                          "written inside the list's folder, give a path relative to it")
    target = (folder / text).resolve()
    if target != folder and folder not in target.parents:
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {text!r} leaves the list's folder {folder}; "
                          "stimuli are written inside it")
    if Path(text).suffix.lower() not in STIMULUS_SUFFIXES:
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {text!r} is not a mesh file this command writes "
                          f"(expected {' or '.join(STIMULUS_SUFFIXES)})")


def _check_not_the_reference(list_path: Path, entry, stimulus, reference) -> None:
    """An existing stimulus must be a noisy copy of its reference: the same number of vertices and the same faces
    (noise moves vertices only; a mesh made from another reference would be measured against the wrong one), and
    not exactly the reference's vertices (MRMS 0)."""
    if stimulus.vertices.shape != reference.vertices.shape or not np.array_equal(stimulus.faces, reference.faces):
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {entry.stimulus} ({stimulus.vertices.shape[0]} "
                          f"vertices, {stimulus.faces.shape[0]} faces) does not have the vertices and faces of its "
                          f"reference {entry.reference} ({reference.vertices.shape[0]} vertices, "
                          f"{reference.faces.shape[0]} faces): it was made from another mesh; remove it and rerun")
    if np.array_equal(stimulus.vertices, reference.vertices):
        raise JndlabError(f"{list_path}: line {entry.line}: stimulus {entry.stimulus} is identical to its reference "
                          f"{entry.reference} (MRMS 0): a validation stimulus must differ from it")


def _write_list(source: Path, target: Path, built: dict, *, overwrite: bool) -> None:
    """The source list with ``mrms`` and ``fmpd`` columns (added or filled); comments and order kept."""
    lines = source.read_text(encoding="utf-8").splitlines()
    out, header = [], None
    for line in lines:
        if not line.strip() or line.lstrip().startswith("#"):
            out.append(line)
            continue
        cells = line.split("\t")
        if header is None:
            header = [c.strip() for c in cells]
            header += [c for c in ("mrms", "fmpd") if c not in header]
            out.append("\t".join(header))
            continue
        row = dict(zip(header, [c.strip() for c in cells]))
        b = built.get(row["stimulus"])
        row["mrms"] = f"{b.mrms:.6g}" if b is not None and np.isfinite(b.mrms) else row.get("mrms", "n/a")
        row["fmpd"] = f"{b.fmpd:.6g}" if b is not None and np.isfinite(b.fmpd) else row.get("fmpd", "n/a")
        out.append("\t".join(row.get(c, "n/a") for c in header))
    atomic_write_text(target, "\n".join(out) + "\n", overwrite=overwrite)
