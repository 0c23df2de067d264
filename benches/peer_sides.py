#!/usr/bin/env python3
"""The Python sides of benches/compare_peers.py, one subprocess each (run by it, not by hand):

    peer_sides.py prepare --cache DIR --images A.png[,B.png] --ns 10,50,100 [--onnx]
    peer_sides.py torch|ort|prn --cache DIR --image A.png --n N --runs R --warmup W --threads T --out OUT.json

``prepare`` builds (once; cached) the full-size seeded weights (peer_weights.py), the score
threshold per (image, N) from an uncapped reference run (whose detections it keeps too), and with ``--onnx`` the ONNX export
of the torchvision model per (image, N) (the export bakes the score threshold and the cap in).
The timing sides load only cached files and write one JSON record each:

    {"side", "threads", "load_ms", "runs", "stages_ms": {stage: [ms per run]},
     "end_to_end_ms": [..], "detections": [{"box", "score", "label"}], "versions": {..}}

Stages are timed by calling the model's own modules one after another (torch.no_grad), the
end to end time is the model's own call on the decoded image (uint8 -> float included), in
separate runs after the staged ones; the detections are those of the last end-to-end run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

TV_STAGES = ["preprocess", "backbone", "fpn", "rpn", "box_roi_align", "box_head", "box_post", "mask_roi_align",
             "mask_head", "paste"]


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_rgb(path) -> np.ndarray:
    from PIL import Image
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def now() -> float:
    return time.perf_counter()


def versions() -> dict:
    import torch
    import torchvision
    v = {"torch": torch.__version__, "torchvision": torchvision.__version__, "numpy": np.__version__}
    try:
        import onnxruntime
        import onnx
        v.update(onnxruntime=onnxruntime.__version__, onnx=onnx.__version__)
    except ImportError:
        pass
    return v


# ------------------------------------------------------------------------------ prepare


def _tv_uncapped(model, rgb):
    import torch
    rh = model.roi_heads
    saved = rh.score_thresh, rh.detections_per_img
    rh.detections_per_img = 10000
    with torch.no_grad():
        out = model([torch.from_numpy(rgb).permute(2, 0, 1).float() / 255])[0]
    rh.score_thresh, rh.detections_per_img = saved
    return tv_dets(out)


def _prn_uncapped(model, cfg, rgb):
    import torch
    import detectron2_ref as d2
    bp = model.roi_heads.box_predictor
    saved = bp.test_topk_per_image
    bp.test_topk_per_image = 10000
    with torch.no_grad():
        inst = d2.DefaultPredictor(cfg, model)(rgb[:, :, ::-1])["instances"]
    bp.test_topk_per_image = saved
    return prn_dets(inst)


def _conditioning_tv(model, rgb, n, thresh) -> dict:
    """Reruns the heads on the RPN proposals moved by +-1e-3 px (a port's float rounding):
    worst box IoU / score change of the N detections (the bench accepts IoU >= 0.99,
    scores within 1e-3)."""
    import torch
    from torchvision.ops import box_iou
    rh = model.roi_heads
    x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
    saved = rh.score_thresh, rh.detections_per_img
    rh.score_thresh, rh.detections_per_img = thresh, n
    try:
        with torch.no_grad():
            il, _ = model.transform([x])
            feats = model.backbone(il.tensors)
            props, _ = model.rpn(il, feats)
            ref = rh(feats, props, il.image_sizes)[0][0]
            g = torch.Generator().manual_seed(31337)
            noisy = [p + (torch.rand(p.shape, generator=g) * 2 - 1) * 1e-3 for p in props]
            per = rh(feats, noisy, il.image_sizes)[0][0]
    finally:
        rh.score_thresh, rh.detections_per_img = saved
    if len(ref["boxes"]) != len(per["boxes"]) or not torch.equal(ref["labels"], per["labels"]):
        return {"same": False}
    iou = box_iou(ref["boxes"], per["boxes"]).diagonal()
    return {"same": True, "worst_iou": float(iou.min()), "worst_score_diff": float((ref["scores"] - per["scores"]).abs().max())}


def _conditioning_prn(model, cfg, rgb, n, thresh) -> dict:
    """_conditioning_tv for the PointRend reference (box head and box inference rerun)."""
    import torch
    import detectron2_ref as d2
    from detectron2_ref.structures import Boxes, Instances
    from torchvision.ops import box_iou
    rh = model.roi_heads
    bp = rh.box_predictor
    saved = bp.test_score_thresh, bp.test_topk_per_image
    bp.test_score_thresh, bp.test_topk_per_image = thresh, n
    predictor = d2.DefaultPredictor(cfg, model)
    try:
        with torch.no_grad():
            bgr = rgb[:, :, ::-1]
            im = predictor.aug.get_transform(bgr).apply_image(bgr)
            images = model.preprocess_image([{"image": torch.as_tensor(im.astype("float32").transpose(2, 0, 1))}])
            feats = model.backbone(images.tensor)
            props, _ = model.proposal_generator(images, feats)
            ref = rh._forward_box(feats, props)[0]
            g = torch.Generator().manual_seed(31337)
            p = props[0]
            t = p.proposal_boxes.tensor
            noisy = Instances(p.image_size, proposal_boxes=Boxes(t + (torch.rand(t.shape, generator=g) * 2 - 1) * 1e-3),
                              objectness_logits=p.objectness_logits)
            per = rh._forward_box(feats, [noisy])[0]
    finally:
        bp.test_score_thresh, bp.test_topk_per_image = saved
    if len(ref) != len(per) or not torch.equal(ref.pred_classes, per.pred_classes):
        return {"same": False}
    iou = box_iou(ref.pred_boxes.tensor, per.pred_boxes.tensor).diagonal()
    return {"same": True, "worst_iou": float(iou.min()), "worst_score_diff": float((ref.scores - per.scores).abs().max())}


def prepare(args) -> int:
    import torch
    import peer_weights as pw
    torch.set_num_threads(args.threads)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    calib = [Path(p) for p in args.calib.split(",")]
    images = [Path(p) for p in args.images.split(",")]
    ns = [int(n) for n in args.ns.split(",")]
    key = {"version": pw.WEIGHTS_VERSION, "calib_sha256": [sha256(p) for p in calib], "torch": torch.__version__}
    models = ["tv", "prn"] if args.models == "all" else args.models.split(",")
    for which in models:
        name = pw.TV_NAME if which == "tv" else pw.PRN_NAME
        st, side = cache / f"{name}.safetensors", cache / f"{name}.json"
        info = json.loads(side.read_text()) if side.exists() else {}
        if not st.exists() or info.get("key") != key or info.get("sha256") != sha256(st):
            pw.log(f"building {st} (full size, seeded; takes minutes)")
            t0 = now()
            if which == "tv":
                model, cfg = pw.make_tv([torch.from_numpy(load_rgb(p)).permute(2, 0, 1).float() / 255 for p in calib])
            else:
                model, _ = pw.make_prn([load_rgb(p)[:, :, ::-1].copy() for p in calib])
                cfg = pw.d2r.seg3d_config(pw.PRN_SPEC, pw.prn_cfg())
            info = {"key": key, "sha256": pw.save(model, cfg, st), "build_s": round(now() - t0, 1), "images": {}}
            side.write_text(json.dumps(info, indent=1, sort_keys=True))
            pw.log(f"built {st} in {info['build_s']} s")
        model = prn_cfg = None
        for img in images:
            ik = f"{img.name}:{sha256(img)[:16]}"
            rec = info["images"].get(ik, {})
            if "detections" in rec and all(str(n) in rec.get("per_n", {}) for n in ns):
                continue
            if model is None:
                if which == "tv":
                    model = pw.load_tv(st)
                else:
                    model, prn_cfg = pw.load_prn(st)
            rgb = load_rgb(img)
            dets = _tv_uncapped(model, rgb) if which == "tv" else _prn_uncapped(model, prn_cfg, rgb)
            scores = [d["score"] for d in dets]
            per_n = dict(rec.get("per_n", {}), **pw.thresholds(scores, ns))
            for n in ns:
                th = per_n[str(n)]["score_thresh"]
                per_n[str(n)]["conditioning"] = (_conditioning_tv(model, rgb, n, th) if which == "tv"
                                                 else _conditioning_prn(model, prn_cfg, rgb, n, th))
            rec = {"path": str(img), "uncapped_detections": len(scores),
                   "top_scores": [round(s, 4) for s in sorted(scores, reverse=True)[:5]], "per_n": per_n,
                   # the reference's uncapped detections, by descending score: its first N are
                   # what it keeps with cap N and the N-th threshold (compare_peers checks seg3d
                   # against them when the reference side itself is not run)
                   "detections": sorted(dets, key=lambda d: -d["score"])}
            info["images"][ik] = rec
            side.write_text(json.dumps(info, indent=1, sort_keys=True))
            pw.log(f"{name} on {image_tag(img)}: {len(scores)} uncapped detections, "
                   + ", ".join(f"N={n}: thresh {per_n[str(n)]['score_thresh']:.4f} gap {per_n[str(n)]['gap']:.2e}"
                               for n in ns))
        if which == "tv" and args.onnx:
            for img in images:
                ik = f"{img.name}:{sha256(img)[:16]}"
                for n in ns:
                    path = onnx_path(cache, img, n)
                    meta = path.with_suffix(".json")
                    want = {"weights_sha256": info["sha256"], "image": ik, "n": n,
                            "score_thresh": info["images"][ik]["per_n"][str(n)]["score_thresh"]}
                    if path.exists() and meta.exists() and json.loads(meta.read_text()) == want:
                        continue
                    if model is None:
                        model = pw.load_tv(st)
                    export_onnx(model, load_rgb(img), n, want["score_thresh"], path)
                    meta.write_text(json.dumps(want, sort_keys=True))
    return 0


def onnx_path(cache: Path, img: Path, n: int) -> Path:
    import peer_weights as pw
    return Path(cache) / f"{pw.TV_NAME}_{image_tag(img)}_n{n}.onnx"


def image_tag(img: Path) -> str:
    """tum_desk_color, sample_color: both frames are called color.png."""
    return f"{Path(img).resolve().parent.name}_{Path(img).stem}"


def export_onnx(model, rgb, n, thresh, path: Path) -> None:
    """torchvision's own ONNX route (TorchScript-based exporter, as its test_onnx.py does)."""
    import torch
    import peer_weights as pw
    rh = model.roi_heads
    rh.score_thresh, rh.detections_per_img = thresh, n
    x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
    pw.log(f"exporting {path.name}")
    t0 = now()
    tmp = path.with_suffix(".tmp.onnx")
    import warnings
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's many known, harmless warnings
        torch.onnx.export(model, ([x],), str(tmp), opset_version=17, dynamo=False, do_constant_folding=True,
                          input_names=["image"], output_names=["boxes", "labels", "scores", "masks"],
                          dynamic_axes={"image": [1, 2]})
    tmp.replace(path)
    pw.log(f"exported {path.name} in {now() - t0:.1f} s ({path.stat().st_size / 1e6:.0f} MB)")


# ------------------------------------------------------------------------------ timing sides


def _thresh(cache: Path, name: str, img: Path, n: int) -> float:
    info = json.loads((cache / f"{name}.json").read_text())
    return info["images"][f"{img.name}:{sha256(img)[:16]}"]["per_n"][str(n)]["score_thresh"]


def _record(side, threads, load_ms, runs, stages, e2e, dets) -> dict:
    return {"side": side, "threads": threads, "load_ms": load_ms, "runs": runs, "stages_ms": stages,
            "end_to_end_ms": e2e, "detections": dets, "versions": versions()}


def side_torch(args) -> dict:
    import torch
    import peer_weights as pw
    from torchvision.models.detection.roi_heads import maskrcnn_inference
    torch.set_num_threads(args.threads)
    cache, img = Path(args.cache), Path(args.image)
    t0 = now()
    model = pw.load_tv(cache / f"{pw.TV_NAME}.safetensors")
    load_ms = (now() - t0) * 1e3
    rh = model.roi_heads
    rh.score_thresh, rh.detections_per_img = _thresh(cache, pw.TV_NAME, img, args.n), args.n
    rgb = load_rgb(img)
    orig = [tuple(rgb.shape[:2])]

    def staged():
        t = {}
        s = now()
        x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
        il, _ = model.transform([x])
        t["preprocess"] = now() - s; s = now()
        body = model.backbone.body(il.tensors)
        t["backbone"] = now() - s; s = now()
        feats = model.backbone.fpn(body)
        t["fpn"] = now() - s; s = now()
        props, _ = model.rpn(il, feats)
        t["rpn"] = now() - s; s = now()
        bf = rh.box_roi_pool(feats, props, il.image_sizes)
        t["box_roi_align"] = now() - s; s = now()
        cl, br = rh.box_predictor(rh.box_head(bf))
        t["box_head"] = now() - s; s = now()
        boxes, scores, labels = rh.postprocess_detections(cl, br, props, il.image_sizes)
        t["box_post"] = now() - s; s = now()
        mf = rh.mask_roi_pool(feats, boxes, il.image_sizes)
        t["mask_roi_align"] = now() - s; s = now()
        probs = maskrcnn_inference(rh.mask_predictor(rh.mask_head(mf)), labels)
        t["mask_head"] = now() - s; s = now()
        res = [{"boxes": b, "labels": lab, "scores": sc, "masks": m} for b, lab, sc, m in zip(boxes, labels, scores, probs)]
        out = model.transform.postprocess(res, il.image_sizes, orig)[0]
        t["paste"] = now() - s
        return t, out

    def e2e():
        x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
        return model([x])[0]

    with torch.no_grad():
        stages, e2e_ms, out, sout = _time(staged, e2e, args)
    _same_or_die(tv_dets(sout), tv_dets(out), "staged torch run differs from the model's own forward")
    return _record("torch", torch.get_num_threads(), load_ms, args.runs, stages, e2e_ms, tv_dets(out))


def tv_dets(out) -> list:
    return [{"box": [float(v) for v in b], "score": float(s), "label": int(lab)}
            for b, s, lab in zip(out["boxes"], out["scores"], out["labels"])]


def _same_or_die(a: list, b: list, what: str) -> None:
    ok = len(a) == len(b) and all(x["label"] == y["label"] and abs(x["score"] - y["score"]) <= 1e-6
                                  and max(abs(p - q) for p, q in zip(x["box"], y["box"])) <= 1e-3 for x, y in zip(a, b))
    if not ok:
        raise SystemExit(what)


def _time(staged, e2e, args):
    for _ in range(args.warmup):
        staged()
        e2e()
    stages: dict = {}
    sout = None
    for _ in range(args.runs):
        t, sout = staged()
        for k, v in t.items():
            stages.setdefault(k, []).append(v * 1e3)
    e2e_ms, out = [], None
    for _ in range(args.runs):
        s = now()
        out = e2e()
        e2e_ms.append((now() - s) * 1e3)
    return stages, e2e_ms, out, sout


def side_ort(args) -> dict:
    import onnxruntime as ort
    cache, img = Path(args.cache), Path(args.image)
    path = onnx_path(cache, img, args.n)
    t0 = now()
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    load_ms = (now() - t0) * 1e3
    rgb = load_rgb(img)
    iname = sess.get_inputs()[0].name

    def e2e():
        x = np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) / np.float32(255)
        boxes, labels, scores, _masks = sess.run(None, {iname: x})
        return {"boxes": boxes, "labels": labels, "scores": scores}

    for _ in range(args.warmup):
        e2e()
    e2e_ms, out = [], None
    for _ in range(args.runs):
        s = now()
        out = e2e()
        e2e_ms.append((now() - s) * 1e3)
    return _record("ort", args.threads, load_ms, args.runs, {}, e2e_ms, tv_dets(out))


def side_prn(args) -> dict:
    import torch
    import peer_weights as pw
    import detectron2_ref as d2
    from detectron2_ref import postprocess as d2post
    from detectron2_ref.meta_arch import GeneralizedRCNN
    torch.set_num_threads(args.threads)
    # the reference also returns the pasted soft masks (a fixture aid, not in detectron2):
    # switched off here so that pasting costs what detectron2's does
    orig_paste = d2post.paste_masks_in_image
    d2post.paste_masks_in_image = lambda m, b, s, threshold=0.5, return_soft=False: (
        orig_paste(m, b, s, threshold=threshold, return_soft=False), None)
    cache, img = Path(args.cache), Path(args.image)
    t0 = now()
    model, cfg = pw.load_prn(cache / f"{pw.PRN_NAME}.safetensors")
    load_ms = (now() - t0) * 1e3
    rh = model.roi_heads
    bp = rh.box_predictor
    bp.test_score_thresh, bp.test_topk_per_image = _thresh(cache, pw.PRN_NAME, img, args.n), args.n
    predictor = d2.DefaultPredictor(cfg, model)
    rgb = load_rgb(img)
    fpn = model.backbone

    class Given(torch.nn.Module):  # stands in for the bottom-up network when timing the FPN alone
        def __init__(self, out):
            super().__init__()
            self.out = out

        def forward(self, x):
            return self.out

    def staged():
        t = {}
        s = now()
        bgr = rgb[:, :, ::-1]
        h, w = bgr.shape[:2]
        im = predictor.aug.get_transform(bgr).apply_image(bgr)
        inputs = {"image": torch.as_tensor(im.astype("float32").transpose(2, 0, 1)), "height": h, "width": w}
        images = model.preprocess_image([inputs])
        t["preprocess"] = now() - s; s = now()
        body = fpn.bottom_up(images.tensor)
        t["backbone"] = now() - s; s = now()
        real = fpn.bottom_up
        fpn._modules["bottom_up"] = Given(body)
        try:
            feats = fpn(images.tensor)
        finally:
            fpn._modules["bottom_up"] = real
        t["fpn"] = now() - s; s = now()
        props, _ = model.proposal_generator(images, feats)
        t["rpn"] = now() - s; s = now()
        bf = rh.box_pooler([feats[f] for f in rh.box_in_features], [p.proposal_boxes for p in props])
        t["box_roi_align"] = now() - s; s = now()
        preds = bp(rh.box_head(bf))
        t["box_head"] = now() - s; s = now()
        inst, _ = bp.inference(preds, props)
        t["box_post"] = now() - s
        t["mask_roi_align"] = 0.0  # PointRend samples its own points: part of mask_head
        s = now()
        inst = rh.forward_with_given_boxes(feats, inst)
        t["mask_head"] = now() - s; s = now()
        out = GeneralizedRCNN._postprocess(inst, [inputs], images.image_sizes)[0]["instances"]
        t["paste"] = now() - s
        return t, out

    def e2e():
        return predictor(rgb[:, :, ::-1])["instances"]

    with torch.no_grad():
        stages, e2e_ms, out, sout = _time(staged, e2e, args)
    _same_or_die(prn_dets(sout), prn_dets(out), "staged PointRend run differs from the predictor's own call")
    return _record("prn", torch.get_num_threads(), load_ms, args.runs, stages, e2e_ms, prn_dets(out))


def prn_dets(inst) -> list:
    return [{"box": [float(v) for v in b], "score": float(s), "label": int(lab)}
            for b, s, lab in zip(inst.pred_boxes.tensor, inst.scores, inst.pred_classes)]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["prepare", "torch", "ort", "prn"])
    ap.add_argument("--cache", required=True)
    ap.add_argument("--images", help="prepare: images to compute thresholds / exports for (comma-separated)")
    ap.add_argument("--calib", help="prepare: calibration images (comma-separated)")
    ap.add_argument("--models", default="all", help="prepare: tv, prn or all")
    ap.add_argument("--ns", default="10,50,100")
    ap.add_argument("--onnx", action="store_true")
    ap.add_argument("--image")
    ap.add_argument("--n", type=int)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--out")
    args = ap.parse_args()
    if args.what == "prepare":
        return prepare(args)
    rec = {"torch": side_torch, "ort": side_ort, "prn": side_prn}[args.what](args)
    Path(args.out).write_text(json.dumps(rec))
    return 0


if __name__ == "__main__":
    sys.exit(main())
