"""``vbc-export CKPT OUT_DIR``: a trained checkpoint's controller for a robot's control loop.

Writes into OUT_DIR, all at once, ``policy.pt2`` (the deterministic policy as a
``torch.export`` program), ``policy.onnx`` (the same, checked against torch through
onnxruntime) and ``controller.json``; ``vbc_trl.deploy.controller.ServoController.load(OUT_DIR)``
runs them with numpy and onnxruntime only (``vbc_trl.rl.policy_export``)::

    vbc-export runs/<run>/checkpoints/epoch_001000.ckpt exported/
    python -m vbc_trl.recipes.export CKPT exported/ --overwrite

The checkpoint is read once and verified (``vbc_trl.store.checkpoint_archive.read_verified``),
and the export made from that read. A checkpoint that cannot be read (damaged, or holding
anything the writer does not write), one not signed with ``--signing-key`` under
``--require-signature``, or an OUT_DIR that exists and is not an empty folder (without
``--overwrite``), is one line on stderr and exit code 2, before anything is written.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from ..runs.cli import (
    ArgumentParser,
    add_signature_flags,
    check_out_dir,
    fail,
    show,
)


def parse_args(argv: Sequence[str] | None):
    p = ArgumentParser(prog="vbc-export", description="Export a checkpoint's deterministic policy "
                       "(torch.export, ONNX) and the controller that runs it on numpy and onnxruntime.")
    p.add_argument("checkpoint", metavar="CKPT", help="a vbc-trl training checkpoint (.ckpt)")
    p.add_argument("out_dir", metavar="OUT_DIR", help="the folder to write (made if missing)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT_DIR if it holds files")
    add_signature_flags(p)
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    out_dir = Path(args.out_dir)
    check_out_dir(out_dir, args.overwrite, flag="OUT_DIR")
    from ..store import options
    from ..store.checkpoint_archive import read_verified

    try:  # a bad key setting; a damaged or unsigned checkpoint, read once here and handed on
        key = options.required_key(args.signing_key, args.require_signature, ("--signing-key", "--require-signature"))
        archive = read_verified(args.checkpoint, key=key)
    except ValueError as err:
        fail(str(err))
    from ..rl.checkpoint import read_checkpoint
    from ..rl.policy_export import export_checkpoint

    try:  # parts a reader needs missing, or a policy that does not fit its env part
        read_checkpoint(archive)
        export_checkpoint(archive, out_dir)
    except ValueError as err:
        fail(str(err))
    show(f"wrote {out_dir}/: policy.pt2, policy.onnx, controller.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
