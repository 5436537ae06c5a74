"""The policy that closed-loop trials drive: a run's net on ONNX Runtime, exported once and reused.

At batch 1 a trial's time went mostly to eager torch; the exported graph on ONNX Runtime runs the
same net several times faster. So `backend="auto"` (the default of `fusionnav navigate` and of the
reproduce study's trials) runs a run directory on ONNX Runtime when onnxruntime is installed,
"onnx" insists on it and "torch" keeps the run on torch.

The graph is the one `fusionnav export RUN` deploys (the default export settings: 8-bit and int8
layers only where they stay within the parity tolerance of torch), so trials drive what the robot
runs. It is RUN/model.onnx when that file holds the run's current weights and takes the trials'
frames; otherwise it is exported once into RUN/onnx/trials-HxW.onnx. Every export records the
SHA-256 of the weights it holds (`weights_sha256` in its metadata), and a file whose weights the
run no longer has is exported again. An exported `.onnx` given as RUN runs as it is.
"""

from __future__ import annotations

import functools
import importlib.util
import logging
from pathlib import Path

from fusionnav.errors import UserError
from fusionnav.policy import load_policy
from fusionnav.policy.onnx_policy import OnnxPolicy, import_onnxruntime
from fusionnav.train.run_config import RunConfig, weights_sha256

BACKENDS = ("auto", "onnx", "torch")
DEPLOYED_FILE = "model.onnx"  # where `fusionnav export RUN` writes
CACHE_DIR = "onnx"

log = logging.getLogger("fusionnav")


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise UserError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def trial_policy_maker(
    run: str | Path,
    camera_hw: tuple[int, int],
    modality: str | None = None,
    backend: str = "auto",
    threads: int = 1,
) -> functools.partial:
    """A picklable `make_policy()` for `run_trials_in_processes` (call it once for `run_trials`):
    `run`'s net on `backend` for frames of `camera_hw` (height, width), with `threads` inference
    threads. On ONNX Runtime it exports the run first when no current export takes these frames."""
    run = Path(run)
    check_backend(backend)
    if run.suffix == ".onnx":
        if backend == "torch":
            raise UserError(f"{run} is an exported ONNX file and runs only on ONNX Runtime; pass its run directory")
        return functools.partial(load_policy, run, modality=modality, onnx_threads=threads)
    on_onnx = backend == "onnx" or (backend == "auto" and importlib.util.find_spec("onnxruntime") is not None)
    if not on_onnx:
        return functools.partial(load_policy, run, modality=modality)
    try:
        exported = trial_export(run, camera_hw)
    except UserError as err:
        if backend == "onnx":
            raise
        load_policy(run, modality=modality)  # a run that torch cannot drive either fails here, with its own error
        log.warning(f"fusionnav: warning: trials run on torch, the run could not be exported: {err}")
        return functools.partial(load_policy, run, modality=modality)
    return functools.partial(load_policy, exported, modality=modality, onnx_threads=threads)


def trial_export(run_dir: str | Path, camera_hw: tuple[int, int]) -> Path:
    """An ONNX file of `run_dir`'s current weights that takes frames of `camera_hw`, exported with
    the deployed settings into RUN/onnx/ when neither RUN/model.onnx nor an earlier trial export is one."""
    import_onnxruntime()
    run_dir = Path(run_dir)
    RunConfig.read(run_dir).check_finished(run_dir)
    weights = weights_sha256(run_dir)
    cached = run_dir / CACHE_DIR / f"trials-{camera_hw[0]}x{camera_hw[1]}.onnx"
    for path in (run_dir / DEPLOYED_FILE, cached):
        if path.is_file():
            try:
                policy = OnnxPolicy(path)
            except UserError:  # unreadable or foreign: export anew
                continue
            takes_frames = not policy.raw_frames or tuple(policy.frame_hw) == tuple(camera_hw)
            if policy.metadata.get("weights_sha256") == weights and takes_frames:
                return path
    if importlib.util.find_spec("onnx") is None:
        raise UserError(
            f"exporting {run_dir} for ONNX Runtime needs the onnx package; pip install 'fusionnav[deploy]', "
            "or drive on torch with --backend torch"
        )
    from fusionnav.export.onnx_export import export_onnx  # torch: only when there is something to export

    cached.parent.mkdir(exist_ok=True)
    return export_onnx(run_dir, cached, camera_hw=tuple(camera_hw)).path
