"""The decoded-frame cache: frames read back exactly, caches sharing a folder stay apart, subsets read only
their own frames."""
import pickle

import numpy as np
import torch

from eposenet_core.data.datasets.base import SubsetDataset
from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.data.frame_cache import FrameCache
from eposenet_core.models.heads import EquivariantHead


def test_frames_read_back_exactly_also_after_pickling(tmp_path, tiny_spec):
    dataset = SyntheticDataset(tiny_spec, "train")
    cache = FrameCache(dataset, lambda image: image[::2, ::2], tmp_path)
    assert len(cache) == len(dataset)
    for index in (0, 5, len(dataset) - 1):
        assert np.array_equal(cache[index], dataset.load_image(index)[::2, ::2])
    worker_copy = pickle.loads(pickle.dumps(cache))  # what a DataLoader worker gets
    assert np.array_equal(worker_copy[3], cache[3])


def test_caches_sharing_a_folder_do_not_overwrite_each_other(tmp_path, tiny_spec):
    train, test = SyntheticDataset(tiny_spec, "train"), SyntheticDataset(tiny_spec, "test")
    first = FrameCache(train, lambda image: image, tmp_path, "train-0")
    second = FrameCache(test, lambda image: image, tmp_path, "train-0")  # another run, same --cache-dir
    assert first.path != second.path
    assert np.array_equal(first[1], train.load_image(1)) and np.array_equal(second[1], test.load_image(1))
    folder = first.path.parent
    del first
    assert not folder.exists()  # removed with its cache


def test_a_subset_of_a_random_access_dataset_reads_only_its_frames(tiny_spec):
    dataset = SyntheticDataset(tiny_spec, "train")
    subset = SubsetDataset(dataset, np.array([2, 7]))
    images = list(subset.iter_images())
    assert len(images) == 2 and sorted(dataset._cache) == [2, 7]  # nothing else was rendered


def test_equivariant_head_of_a_blank_frame_has_finite_gradients():
    head = EquivariantHead(fields=4, group_order=8, mlp_dims=(8, 8))
    features = torch.zeros(2, 32, requires_grad=True)
    position, quaternion = head(features)
    (position.sum() + quaternion.sum()).backward()
    assert torch.isfinite(features.grad).all()
    assert all(torch.isfinite(p.grad).all() for p in head.parameters() if p.grad is not None)
