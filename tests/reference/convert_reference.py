#!/usr/bin/env python3
"""Checkpoints for the weights-convert tests, written the way torchvision and detectron2 write theirs.

Run from the repository root with the reference venv (see tests/reference/README.md):

    $SEG3D_REF_VENV/bin/python tests/reference/convert_reference.py

It reads the committed fixture weights (``tests/fixtures/{tv_r18n,tv_r18n_f16,d2_prn,d2_mrcnn}.safetensors``,
written by torchvision_reference.py and d2_reference.py) and writes ``tests/fixtures/convert/``:

* ``tv_r18n.pth``: ``torch.save(state_dict, f, _use_new_zipfile_serialization=False)`` of
  tv_r18n, float32: the legacy stream format of PyTorch < 1.6, which is how torchvision's published
  ``maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth`` (2019) is stored. The state dict is an ``OrderedDict``
  with the ``_metadata`` attribute ``Module.state_dict()`` attaches.
* ``tv_r18n_f16_module.pth``: ``torch.save(state_dict, f)`` (ZIP archive) of tv_r18n_f16 (float16)
  as a fine-tune wrapped in ``nn.DataParallel`` saves it: every name prefixed with ``module.``, plus
  the ``num_batches_tracked`` counter (int64) a trainable ``BatchNorm2d`` has beside each
  running_mean, and the keypoint head's ``kps_score_lowres`` predictor (float16 [17, 16, 4, 4]) a
  fine-tune with an extra head carries, which the model does not use (``--allow-extra`` drops it).
* ``d2_prn.pkl``: the detectron2 model-zoo layout, ``pickle.dump({"model": {name: numpy float32
  array}, "__author__": "Detectron2 Model Zoo", "matching_heuristics": True}, f)`` with pickle's
  default protocol (4; detectron2's ``tools/convert-torchvision-to-d2.py`` calls ``pickle.dump``
  the same way), and the ``pixel_mean`` / ``pixel_std`` buffers (shape [3, 1, 1]) that detectron2
  before v0.2 kept in its state dicts.
* ``d2_mrcnn.pth``: what detectron2's ``Checkpointer.save`` writes during training:
  ``torch.save({"model": state_dict, "optimizer": SGD.state_dict(), "scheduler":
  {"base_lrs": [...], "last_epoch": N}, "iteration": N}, f)`` (LRMultiplier keeps only those two
  scheduler fields). The SGD has momentum buffers for the two box-predictor parameters only (the
  ones given a gradient before its one step), so the file stays small.
* ``arrays_p{0..5}.pkl``: the same small dict of numpy arrays (C and Fortran order, big-endian,
  float16, float64, an int64 scalar) pickled with each protocol, for the pickle reader's unit tests.
* ``tensors.pth`` / ``tensors_legacy.pth``: a tiny state dict in both torch.save formats with a
  float16, a bfloat16 and a float64 tensor, a transposed (non-contiguous) view sharing its storage
  with another tensor, a slice at a storage offset, an ``nn.Parameter`` and an int64 scalar.
* ``malicious.pkl`` / ``malicious.pth``: a pickle (and a torch.save-style ZIP whose data.pkl is one)
  that calls ``os.system`` when Python unpickles it. The converter must refuse both by name.

The ZIP and legacy formats embed random ids (storage keys are object addresses; the ZIP has a
serialization id), so regenerated .pth files differ byte-wise while holding the same tensors.
Sizes: see tests/reference/README.md ("Fixture size budget").
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open

ROOT = Path(__file__).resolve().parents[2]
FIX = ROOT / "tests" / "fixtures"
OUT = FIX / "convert"


def load(name: str) -> "collections.OrderedDict[str, torch.Tensor]":
    with safe_open(str(FIX / f"{name}.safetensors"), "pt") as f:
        return collections.OrderedDict((k, f.get_tensor(k)) for k in f.keys())


def with_module_metadata(sd: collections.OrderedDict) -> collections.OrderedDict:
    """Module.state_dict() attaches _metadata (per-module versions); torch.save pickles it as BUILD state."""
    meta = collections.OrderedDict()
    meta[""] = {"version": 1}
    for k in sd:
        meta[k.rsplit(".", 1)[0]] = {"version": 2 if k.endswith("running_mean") else 1}
    sd._metadata = meta
    return sd


def torchvision_files() -> None:
    sd = with_module_metadata(load("tv_r18n"))
    torch.save(sd, OUT / "tv_r18n.pth", _use_new_zipfile_serialization=False)

    half = load("tv_r18n_f16")
    wrapped = collections.OrderedDict()
    for k, v in half.items():
        wrapped["module." + k] = v
        if k.endswith(".running_mean"):
            wrapped["module." + k[: -len("running_mean")] + "num_batches_tracked"] = torch.tensor(41, dtype=torch.long)
    g = torch.Generator().manual_seed(4)
    extra = (torch.randn(17, 16, 4, 4, generator=g) * 0.01).to(torch.float16)
    wrapped["module.roi_heads.keypoint_predictor.kps_score_lowres.weight"] = extra
    torch.save(with_module_metadata(wrapped), OUT / "tv_r18n_f16_module.pth")


def detectron2_files() -> None:
    prn = {k: v.numpy() for k, v in load("d2_prn").items()}
    prn["pixel_mean"] = np.array([103.53, 116.28, 123.675], dtype=np.float32).reshape(3, 1, 1)
    prn["pixel_std"] = np.array([1.0, 1.0, 1.0], dtype=np.float32).reshape(3, 1, 1)
    with open(OUT / "d2_prn.pkl", "wb") as f:
        pickle.dump({"model": prn, "__author__": "Detectron2 Model Zoo", "matching_heuristics": True}, f)

    sd = with_module_metadata(load("d2_mrcnn"))
    params = [torch.nn.Parameter(v.clone()) for v in sd.values()]
    names = list(sd)
    norm = [p for n, p in zip(names, params) if ".norm." in n]
    other = [p for n, p in zip(names, params) if ".norm." not in n]
    opt = torch.optim.SGD(
        [{"params": other, "weight_decay": 1e-4}, {"params": norm, "weight_decay": 0.0}], lr=0.02, momentum=0.9
    )
    for n, p in zip(names, params):
        if n.startswith("roi_heads.box_predictor.cls_score"):
            p.grad = torch.full_like(p, 0.01)
    opt.step()
    iteration = 269999
    data = {
        "model": sd,
        "optimizer": opt.state_dict(),
        "scheduler": {"base_lrs": [0.02, 0.02], "last_epoch": iteration},
        "iteration": iteration,
    }
    torch.save(data, OUT / "d2_mrcnn.pth")


def array_files() -> None:
    c = (np.arange(12, dtype=np.float32) * 0.5 - 2.0).reshape(3, 4)
    arrays = {
        "c": c,
        "f": np.asfortranarray(c),
        "be": c.astype(">f4"),
        "h": c.astype(np.float16),
        "d": c.astype(np.float64).reshape(2, 2, 3),
        "i": np.array(7, dtype=np.int64),
    }
    assert arrays["f"].flags.f_contiguous and not arrays["f"].flags.c_contiguous
    for p in range(6):
        with open(OUT / f"arrays_p{p}.pkl", "wb") as f:
            pickle.dump({"model": arrays, "__author__": "seg3d test", "matching_heuristics": False}, f, protocol=p)


def tensor_files() -> None:
    base = torch.arange(12, dtype=torch.float32).reshape(3, 4) * 0.5 - 2.0
    sd = collections.OrderedDict()
    sd["base"] = base
    sd["transposed"] = base.t()
    sd["row"] = base[1]
    sd["half"] = base.to(torch.float16)
    sd["bf16"] = base.to(torch.bfloat16)
    sd["double"] = base.to(torch.float64)
    sd["param"] = torch.nn.Parameter(base.clone())
    sd["count"] = torch.tensor(7, dtype=torch.long)
    assert not sd["transposed"].is_contiguous() and sd["row"].storage_offset() == 4
    torch.save(sd, OUT / "tensors.pth")
    torch.save(sd, OUT / "tensors_legacy.pth", _use_new_zipfile_serialization=False)


class Exploit:
    """Unpickling this runs a shell command: the kind of file the converter must refuse."""

    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > /tmp/seg3d-pwned",))


def malicious_files() -> None:
    # pickle records os.system under its defining module (posix on Linux); spell it os.system
    # as a hand-written exploit would, by patching the GLOBAL opcode's text.
    data = pickle.dumps({"model": {"backbone.body.conv1.weight": Exploit()}}, protocol=2)
    data = data.replace(b"cposix\nsystem\n", b"cos\nsystem\n")
    assert b"cos\nsystem\n" in data
    (OUT / "malicious.pkl").write_bytes(data)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr("malicious/data.pkl", data)
        z.writestr("malicious/byteorder", "little")
        z.writestr("malicious/version", "3\n")
    (OUT / "malicious.pth").write_bytes(buf.getvalue())


def main() -> None:
    OUT.mkdir(exist_ok=True)
    torchvision_files()
    detectron2_files()
    array_files()
    tensor_files()
    malicious_files()
    total = 0
    for p in sorted(OUT.iterdir()):
        size = p.stat().st_size
        total += size
        print(f"{p.relative_to(ROOT)}: {size} bytes")
    print(f"total {total} bytes")


if __name__ == "__main__":
    main()
