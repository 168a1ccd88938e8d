"""``eposenet-export CKPT -o model.pt``: a TorchScript file of the dense, escnn-free network.

The file carries its preprocessing and metadata (group order, input size,
normalisation, training data) and loads with torch alone; the export is
checked against the checkpoint's own predictions before it is written.
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import List, Optional

import torch

from .checkpoint import load_checkpoint
from .cli_common import run_cli
from .model_io import load_inference_model, model_from_checkpoint, save_torchscript

LOG = logging.getLogger("eposenet.export")
TOLERANCE = 1e-4


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-export", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="checkpoint file or run folder (its best checkpoint)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="TorchScript file to write")
    args = parser.parse_args(argv)
    payload = load_checkpoint(args.checkpoint)
    model, preprocessing = model_from_checkpoint(payload)
    save_torchscript(payload, args.output)
    exported = load_inference_model(args.output)
    torch.manual_seed(0)
    probe = torch.rand(2, 3, preprocessing.crop_size, preprocessing.crop_size)
    with torch.no_grad():
        t_ref, q_ref = model(probe)
    t_exp, q_exp = exported(probe)
    diff = max(float((t_ref - t_exp).abs().max()), float((q_ref - q_exp).abs().max()))
    if diff > TOLERANCE:
        args.output.unlink(missing_ok=True)
        raise ValueError(f"exported model differs from the checkpoint by {diff:.2e} (> {TOLERANCE:g}); not written")
    print(f"wrote {args.output} (N={exported.metadata['group_order']}, input {preprocessing.crop_size} px, "
          f"max abs difference to the checkpoint {diff:.1e})")
    print(json.dumps(exported.metadata, indent=1))
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-export", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
