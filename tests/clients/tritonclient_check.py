"""Checks `seg3d serve` with Triton's own Python client, tritonclient[http]: health, metadata,
inference with JSON tensors and with the binary tensor extension, an encoded PNG as BYTES, a
second model, and errors. Every result is compared, value for value, with what `seg3d detect`
and `seg3d run` wrote for the same frame. tests/cli_serve.rs runs it; it exits non-zero on the
first difference."""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import tritonclient.http as httpclient
from tritonclient.utils import InferenceServerException

TWO_D = ["boxes", "scores", "labels", "classes", "masks"]
checks = 0


def check(condition, what):
    global checks
    if not condition:
        sys.exit(f"tritonclient check failed: {what}")
    checks += 1


def same_2d(result, detections, how):
    """The 2D outputs of `result` against detections.json's records."""
    n = len(detections)
    boxes = result.as_numpy("boxes")
    check(boxes.dtype == np.float32 and boxes.shape == (n, 4), f"{how}: boxes are FP32 [{n}, 4], not {boxes.dtype} {boxes.shape}")
    check(np.array_equal(boxes, np.array([d["bbox"] for d in detections], dtype=np.float32)), f"{how}: boxes")
    check(np.array_equal(result.as_numpy("scores"), np.array([d["score"] for d in detections], dtype=np.float32)), f"{how}: scores")
    check(result.as_numpy("labels").tolist() == [d["label"] for d in detections], f"{how}: labels")
    classes = [c.decode() if isinstance(c, bytes) else c for c in result.as_numpy("classes").tolist()]
    check(classes == [d["class_name"] for d in detections], f"{how}: classes")
    masks = [json.loads(m) for m in result.as_numpy("masks").tolist()]
    check(masks == [d["segmentation"] for d in detections], f"{how}: masks (COCO RLE)")


def one_bytes_json(result, name):
    [value] = result.as_numpy(name).tolist()
    return json.loads(value)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--url", required=True)
    p.add_argument("--model", required=True)
    p.add_argument("--other-model", required=True)
    p.add_argument("--frame", required=True, help="folder with color.rgb, depth.u16, color.png, shape.json")
    p.add_argument("--detect", required=True, help="detections.json of seg3d detect, --model")
    p.add_argument("--other-detect", required=True, help="detections.json of seg3d detect, --other-model")
    p.add_argument("--run", required=True, help="output folder of seg3d run with the pose")
    a = p.parse_args()

    frame = Path(a.frame)
    shape = json.loads((frame / "shape.json").read_text())
    h, w = shape["height"], shape["width"]
    rgb = np.fromfile(frame / "color.rgb", dtype=np.uint8).reshape(h, w, 3)
    depth = np.fromfile(frame / "depth.u16", dtype="<u2").reshape(h, w)
    intrinsics = np.array(shape["intrinsics"], dtype=np.float64)
    pose = np.array(shape["pose"], dtype=np.float64).reshape(4, 4)
    detections = json.loads(Path(a.detect).read_text())["detections"]
    other = json.loads(Path(a.other_detect).read_text())["detections"]
    run = Path(a.run)
    report = json.loads((run / "report.json").read_text())

    client = httpclient.InferenceServerClient(url=a.url)
    check(client.is_server_live(), "server live")
    check(client.is_server_ready(), "server ready")
    check(client.is_model_ready(a.model) and client.is_model_ready(a.other_model), "models ready")
    check(client.is_model_ready(a.model, "1"), "model version 1 ready")
    check(not client.is_model_ready("no_such_model"), "an unknown model is not ready")
    meta = client.get_server_metadata()
    check("binary_tensor_data" in meta["extensions"], f"server metadata names the binary extension: {meta}")
    model = client.get_model_metadata(a.model)
    check([i["name"] for i in model["inputs"]] == ["image", "depth", "intrinsics", "distortion", "pose"], f"inputs {model['inputs']}")
    check(model["versions"] == ["1"], "one version")

    # JSON tensors in and out.
    image = httpclient.InferInput("image", [h, w, 3], "UINT8")
    image.set_data_from_numpy(rgb, binary_data=False)
    outputs = [httpclient.InferRequestedOutput(n, binary_data=False) for n in TWO_D]
    same_2d(client.infer(a.model, [image], outputs=outputs), detections, "JSON")

    # Binary tensors in and out, with depth, intrinsics and the pose: the 3D outputs too.
    inputs = [
        httpclient.InferInput("image", [h, w, 3], "UINT8"),
        httpclient.InferInput("depth", [h, w], "UINT16"),
        httpclient.InferInput("intrinsics", [4], "FP64"),
        httpclient.InferInput("pose", [4, 4], "FP64"),
    ]
    for tensor, values in zip(inputs, [rgb, depth, intrinsics, pose]):
        tensor.set_data_from_numpy(values, binary_data=True)
    result = client.infer(a.model, inputs, parameters={"depth_scale": shape["depth_scale"], "depth_kind": "z"})
    same_2d(result, detections, "binary")
    check(one_bytes_json(result, "lift") == report["lift"], "lift equals report.json's lift")
    check(one_bytes_json(result, "detections3d") == json.loads((run / "detections3d.json").read_text()), "detections3d")
    world = json.loads((run / "detections3d.world.json").read_text())
    check(one_bytes_json(result, "detections3d_world") == world, "detections3d_world equals detections3d.world.json")
    sizes = result.as_numpy("sizes_mm")
    for i, inst in enumerate(report["lift"]["instances"]):
        measured = inst.get("measured_size")
        expected = measured["whd_mm"] if measured else [0.0, 0.0, 0.0]
        check(sizes[i].tolist() == expected, f"sizes_mm of instance {i}")

    # The PNG file itself, as BYTES.
    png = httpclient.InferInput("image", [1], "BYTES")
    png.set_data_from_numpy(np.array([(frame / "color.png").read_bytes()], dtype=np.object_), binary_data=True)
    same_2d(client.infer(a.model, [png]), detections, "PNG as BYTES")

    # The second model.
    image = httpclient.InferInput("image", [h, w, 3], "UINT8")
    image.set_data_from_numpy(rgb, binary_data=True)
    same_2d(client.infer(a.other_model, [image]), other, "second model")

    # Errors: a wrong datatype, an unknown model.
    wrong = httpclient.InferInput("image", [h, w, 3], "FP32")
    wrong.set_data_from_numpy(rgb.astype(np.float32), binary_data=True)
    try:
        client.infer(a.model, [wrong])
        check(False, "FP32 image refused")
    except InferenceServerException as e:
        check(e.status() == "400" and "input `image`: datatype FP32" in e.message(), f"FP32 image refused: {e}")
    try:
        client.infer("no_such_model", [image])
        check(False, "unknown model refused")
    except InferenceServerException as e:
        check(e.status() == "404" and "unknown model `no_such_model`" in e.message(), f"unknown model refused: {e}")

    print(f"tritonclient {httpclient.__name__}: {checks} checks passed")


if __name__ == "__main__":
    main()
