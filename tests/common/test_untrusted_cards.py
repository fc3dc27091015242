"""Model cards and weights files from elsewhere: each example's ``pretrained.load`` refuses them, running nothing.

Every example binds the one registry of :mod:`examples.common.cards`; these tests run
against each binding with a card and weights file copied (or, for QMDP-net, which ships
none yet, made) into a temporary folder.
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from examples.common.integrity import sha256_file
from examples.navnet import pretrained as navnet_pretrained
from examples.qmdpnet import pretrained as qmdpnet_pretrained
from examples.vin import pretrained as vin_pretrained
from tests.hostile import write_crafted_checkpoint


def _copy_shipped(package, name, folder):
    for suffix in (".json", ".pt"):
        shutil.copy(package.FOLDER / f"{name}{suffix}", folder / f"{name}{suffix}")
    return name


def _tiny_qmdpnet(folder):
    from examples.qmdpnet.model import QMDPNet, QMDPNetConfig
    from examples.qmdpnet.pomdp import GridConfig
    from examples.qmdpnet.train import save_weights

    net = QMDPNet(QMDPNetConfig(num_iterations=2, hidden=4))
    save_weights(folder / "tiny.pt", net)
    card = qmdpnet_pretrained.ModelCard(name="tiny", file="tiny.pt", sha256=sha256_file(folder / "tiny.pt"),
                                        pomdp=GridConfig(size=6).to_dict(), config=net.config.to_dict(),
                                        parameters=sum(p.numel() for p in net.parameters()))
    (folder / "tiny.json").write_text(json.dumps(card.to_dict()))
    return "tiny"


EXAMPLES = {
    "navnet": (navnet_pretrained, lambda folder: _copy_shipped(navnet_pretrained, "grid", folder)),
    "vin": (vin_pretrained, lambda folder: _copy_shipped(vin_pretrained, "8", folder)),
    "qmdpnet": (qmdpnet_pretrained, _tiny_qmdpnet),
}


@pytest.fixture(params=sorted(EXAMPLES))
def shipped(request, tmp_path):
    """``(pretrained package, folder, name)``: a loadable card and weights file in ``folder``."""
    package, make = EXAMPLES[request.param]
    folder = tmp_path / "shipped"
    folder.mkdir()
    return package, folder, make(folder)


def _edit_card(folder, card_name, **changes):
    path = folder / f"{card_name}.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **changes}))


def test_the_copy_loads(shipped):
    package, folder, name = shipped
    assert package.verify(name, folder).name == name
    package.load(name, folder=folder)


@pytest.mark.parametrize("where", ["parent", "absolute", "link"])
def test_a_card_pointing_outside_its_folder_is_refused_with_nothing_run(shipped, tmp_path, where):
    package, folder, name = shipped
    marker = tmp_path / "code-ran"
    outside = write_crafted_checkpoint(tmp_path / "outside.pt", marker, format="navnet-checkpoint")
    if where == "link":
        (folder / "link.pt").symlink_to(outside)
        file = "link.pt"
    else:
        file = "../outside.pt" if where == "parent" else str(outside)
    _edit_card(folder, name, file=file, sha256=sha256_file(outside))  # the checksum passes: only the folder refuses
    with pytest.raises(package.PretrainedError, match="file name in the card's folder|leads out of the card's folder"):
        package.load(name, folder=folder)
    with pytest.raises(package.PretrainedError):
        package.verify(name, folder)
    assert not marker.exists(), "unpickling the file outside the folder ran code"


def test_a_tampered_weights_file_is_refused_with_nothing_run(shipped, tmp_path):
    package, folder, name = shipped
    marker = tmp_path / "code-ran"
    write_crafted_checkpoint(folder / f"{name}.pt", marker, format="navnet-checkpoint")  # the card left as it was
    with pytest.raises(package.PretrainedError, match="corrupted or not the shipped file"):
        package.load(name, folder=folder)
    assert not marker.exists(), "unpickling the tampered file ran code"


def test_a_weights_file_with_a_flipped_byte_is_refused(shipped):
    package, folder, name = shipped
    weights = folder / f"{name}.pt"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(package.PretrainedError, match="corrupted or not the shipped file"):
        package.load(name, folder=folder)


def test_a_crafted_weights_file_is_refused_with_nothing_run(shipped, tmp_path):
    package, folder, name = shipped
    marker = tmp_path / "code-ran"
    weights = write_crafted_checkpoint(folder / f"{name}.pt", marker, format="navnet-checkpoint")
    _edit_card(folder, name, sha256=sha256_file(weights))  # card and file replaced together
    with pytest.raises(package.PretrainedError, match="never unpickled"):
        package.load(name, folder=folder)
    assert not marker.exists(), "unpickling the weights file ran code"


@pytest.mark.parametrize("field, value", [("sha256", None), ("file", None), ("file", ""), ("sha256", "abc"),
                                          ("parameters", "many"), ("config", None), ("name", None)])
def test_null_or_malformed_fields_are_refused_by_name(shipped, field, value):
    package, folder, name = shipped
    _edit_card(folder, name, **{field: value})
    with pytest.raises(package.PretrainedError, match=field):
        package.load(name, folder=folder)


def test_the_checksum_is_compared_in_either_case(shipped):
    package, folder, name = shipped
    card = json.loads((folder / f"{name}.json").read_text())
    _edit_card(folder, name, sha256=card["sha256"].upper())
    package.load(name, folder=folder)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_a_missing_device_is_said_to_be_missing(shipped):
    package, folder, name = shipped
    with pytest.raises(package.PretrainedError, match="device 'cuda' is unavailable"):
        package.load(name, folder=folder, device="cuda")


@pytest.mark.parametrize("name", ["../8", "/etc/passwd", "", ".hidden", None])
def test_names_that_are_not_card_names_are_refused(shipped, name):
    package, folder, _ = shipped
    with pytest.raises(package.PretrainedError, match="no shipped policy named"):
        package.card(name, folder)


def test_a_card_that_plans_forever_is_refused(shipped):
    package, folder, name = shipped
    card = json.loads((folder / f"{name}.json").read_text())
    key = {"navnet": "planning_steps", "vin": "k", "qmdpnet": "num_iterations"}[package.__name__.split(".")[1]]
    _edit_card(folder, name, config={**card["config"], key: 10**12})
    with pytest.raises(package.PretrainedError, match=rf"\b{key} must be .*10000"):
        package.load(name, folder=folder)
