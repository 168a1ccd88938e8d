"""One device parser for the trainer, both runtimes and the node."""
import pytest

from eposenet_core.runtime.devices import parse_device
from eposenet_core.runtime.onnx_runner import providers_for


@pytest.mark.parametrize("name,parsed", [("cpu", ("cpu", None)), ("auto", ("auto", None)), ("cuda", ("cuda", None)),
                                         ("cuda:1", ("cuda", 1))])
def test_accepted_names(name, parsed):
    assert parse_device(name) == parsed


@pytest.mark.parametrize("name", ["gpu", "cuda:", "cuda:x", "cpu:0", "auto:1", ""])
def test_other_names_get_one_message(name):
    with pytest.raises(ValueError, match="device must be cpu, cuda, cuda:K or auto"):
        parse_device(name)


def test_the_runtimes_use_it():
    from eposenet_core.runtime.model_files import resolve_device

    for resolve in (resolve_device, lambda name: providers_for(name, ["CPUExecutionProvider"])):
        with pytest.raises(ValueError, match="device must be cpu, cuda, cuda:K or auto, not 'cuda:x'"):
            resolve("cuda:x")
    assert providers_for("auto", ["CPUExecutionProvider"]) == ("cpu", ["CPUExecutionProvider"])
    with pytest.raises(ValueError, match="no CUDA provider"):
        providers_for("cuda:1", ["CPUExecutionProvider"])
