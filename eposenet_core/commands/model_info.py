"""``eposenet-model-info``: print the parameter counts of E-PoseNet and its dense export."""
from __future__ import annotations

import argparse
from typing import List, Optional

from ..models.epose_net import ModelConfig, parameter_report


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--group-order", type=int, nargs="+", default=[8, 1],
                        help="rotation group orders N to report (1 = classical ResNet18 PoseNet)")
    parser.add_argument("--width", type=float, default=1.0, help="channel width multiplier")
    args = parser.parse_args(argv)
    if any(n < 1 for n in args.group_order) or args.width <= 0:
        parser.error("group orders must be >= 1 and the width > 0")
    print(f"{'N':>3} {'width':>6} {'backbone trainable':>19} {'backbone exported':>18} "
          f"{'model trainable':>16} {'model exported':>15}")
    for n in args.group_order:
        r = parameter_report(ModelConfig(group_order=n, width=args.width))
        print(f"{r.group_order:>3} {r.width:>6g} {r.backbone_trainable:>19,} {r.backbone_exported:>18,} "
              f"{r.model_trainable:>16,} {r.model_exported:>15,}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
