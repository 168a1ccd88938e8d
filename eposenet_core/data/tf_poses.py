"""Ground truth from a bag's TF (``--pose-tf WORLD CHILD``): ``/tf`` and ``/tf_static`` read once into a
:class:`~.tf_tree.TfTree`, as motion-capture systems publish a rigid body (world -> body) and a mounting
(docs/training.md, "Ground truth from TF")."""
from __future__ import annotations

from pathlib import Path

from .bags import BagError, read_messages, stamp_to_ns
from .tf_tree import TfError, TfTree

TF_TOPICS = ("/tf", "/tf_static")


def bag_tf_tree(bag: Path) -> TfTree:
    """Every transform on the bag's /tf and /tf_static; a BagError when there is none or TF is inconsistent."""
    tree = TfTree("the bag's TF")
    try:
        for item in read_messages(Path(bag), list(TF_TOPICS)):
            for transform in item.message.transforms:
                t, r = transform.transform.translation, transform.transform.rotation
                tree.add(transform.header.frame_id, transform.child_frame_id, stamp_to_ns(transform.header.stamp),
                         (t.x, t.y, t.z), (r.w, r.x, r.y, r.z), static=item.topic == "/tf_static")
    except TfError as exc:
        raise BagError(f"{bag}: {exc}") from exc
    if not tree.links:
        raise BagError(f"{bag}: no transforms on /tf or /tf_static")
    return tree
