//! The pieces of the pipeline under the `seg3d` command, without running the binary: option
//! parsing, sequence listing, label images, file names, the font and the images.

use std::path::Path;

use burn::tensor::DeviceKind;
use seg3d::backend::{self, Backend, parse_device_kind};
use seg3d::error::OptionField;
use seg3d::{Error, inputs, outputs, render};
use seg3d_core::{Camera, Mask};

#[test]
fn backend_and_device_flags_parse() {
    assert_eq!("flex".parse::<Backend>(), Ok(Backend::Flex));
    assert_eq!("WGPU".parse::<Backend>(), Ok(Backend::Wgpu));
    assert!("cuda".parse::<Backend>().unwrap_err().contains("use flex, ndarray or wgpu"));
    assert_eq!(parse_device_kind("1").unwrap(), DeviceKind::DiscreteGpu(1));
    assert_eq!(parse_device_kind("integrated:0").unwrap(), DeviceKind::IntegratedGpu(0));
    assert_eq!(parse_device_kind("virtual:2").unwrap(), DeviceKind::VirtualGpu(2));
    assert_eq!(parse_device_kind("cpu").unwrap(), DeviceKind::Cpu);
    assert_eq!(parse_device_kind("default").unwrap(), DeviceKind::DefaultDevice);
    for bad in ["gpu", "discrete:x", "cpu:1", ""] {
        let e = parse_device_kind(bad).unwrap_err();
        let Error::InvalidOption(m) = &e else { panic!("{bad}: {e:?}") };
        assert_eq!(m.fields().collect::<Vec<_>>(), [OptionField::Device], "{bad}");
    }
    // A CPU backend has no device to choose; the library names the option fields (the command
    // shows them as flags: `cli.rs`, bad inputs).
    let e = backend::device(Backend::Flex, Some("3")).unwrap_err();
    assert!(e.to_string().contains("`device` is for `backend` wgpu"), "{e}");
    assert!(backend::device(Backend::Flex, None).is_ok());
}

fn touch(p: &Path) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, b"").unwrap();
}

#[test]
fn sequences_pair_files_by_sorted_name() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    for n in ["b", "a", "c"] {
        touch(&d.join(format!("rgb/{n}.png")));
        touch(&d.join(format!("depth/{n}_d.png")));
    }
    touch(&d.join("rgb/notes.txt"));
    let frames = inputs::sequence_dir(d).unwrap();
    let names: Vec<&str> = frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a", "b", "c"]);
    assert_eq!(frames[1].depth, d.join("depth/b_d.png"));

    touch(&d.join("depth/extra.png"));
    let e = inputs::sequence_dir(d).unwrap_err();
    assert!(e.to_string().contains("holds 3 images but"), "{e}");
    let e = inputs::sequence_dir(&d.join("nothing")).unwrap_err();
    assert!(e.to_string().contains("does not exist"), "{e}");

    let assoc = d.join("assoc.txt");
    std::fs::write(&assoc, "# comment\n\n1.5 rgb/a.png 1.51 depth/a_d.png\n2.5 rgb/b.png 2.49 depth/b_d.png\n")
        .unwrap();
    let frames = inputs::associations(&assoc).unwrap();
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[0].name, "1.5");
    assert_eq!(frames[1].color, d.join("rgb/b.png"));
    std::fs::write(&assoc, "1.5 rgb/a.png\n").unwrap();
    let e = inputs::associations(&assoc).unwrap_err();
    assert!(e.to_string().contains("line 1"), "{e}");
}

#[test]
fn label_images_give_one_instance_per_value() {
    let tmp = tempfile::tempdir().unwrap();
    let camera = Camera::pinhole(8, 4, 10.0, 10.0, 4.0, 2.0);
    // 16-bit, with values beyond 255 and a gap.
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(8, 4, |x, _| {
        image::Luma([match x {
            0..2 => 0,
            2..4 => 7,
            _ => 300,
        }])
    });
    let p = tmp.path().join("labels16.png");
    img.save(&p).unwrap();
    let inst = inputs::masks_from_label_png(&p, &camera, &["cup".into()]).unwrap();
    assert_eq!(inst.len(), 2);
    assert_eq!((inst[0].class_name.as_str(), inst[1].class_name.as_str()), ("cup", "object"));
    assert_eq!(inst[0].mask.count(), 8);
    assert_eq!(inst[1].mask.count(), 16);
    // 8-bit.
    let img = image::GrayImage::from_fn(8, 4, |x, y| image::Luma([if y == 0 { 1 } else { (x > 5) as u8 * 2 }]));
    let p = tmp.path().join("labels8.png");
    img.save(&p).unwrap();
    let inst = inputs::masks_from_label_png(&p, &camera, &[]).unwrap();
    assert_eq!(inst.iter().map(|i| i.mask.count()).collect::<Vec<_>>(), [8, 6]);
    // Another size than the camera.
    let other = Camera::pinhole(16, 4, 10.0, 10.0, 8.0, 2.0);
    let e = inputs::masks_from_label_png(&p, &other, &[]).unwrap_err();
    assert!(e.to_string().contains("is 8x4 but the camera intrinsics is 16x4"), "{e}");
}

#[test]
fn output_names_and_folders() {
    assert_eq!(outputs::instance_file_name(3, "dining table", outputs::CloudFormat::Ply), "object_03_dining_table.ply");
    assert_eq!(outputs::instance_file_name(12, "", outputs::CloudFormat::Pcd), "object_12_object.pcd");
    assert_eq!(outputs::file_safe_keep_case("1305031102.175304"), "1305031102.175304");
    assert_eq!(outputs::file_safe_keep_case(".."), "frame");
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("out");
    outputs::prepare_dir(&dir, false, outputs::is_frame_output).unwrap();
    // Every kind of file a run writes, in the camera's and another frame.
    let ours = [
        "object_00_cup.ply",
        "object_00_cup.world.ply",
        "background.base_link.pcd",
        "scene.ply",
        "scene.world.ply",
        "detections3d.json",
        "detections3d.world.json",
        "mask_00_cup.png",
        "instances.png",
        "viewer.html",
        "results.json",
    ];
    for f in ours {
        std::fs::write(dir.join(f), b"old").unwrap();
    }
    std::fs::write(dir.join("mine.txt"), b"keep").unwrap();
    std::fs::write(dir.join("scene_notes.ply"), b"keep").unwrap();
    assert!(matches!(outputs::prepare_dir(&dir, false, outputs::is_frame_output), Err(Error::OutputExists(_))));
    // A front end's own file is cleared only when it names it.
    std::fs::write(dir.join("demo.json"), b"old").unwrap();
    outputs::prepare_dir(&dir, true, outputs::is_frame_output).unwrap();
    assert!(dir.join("demo.json").exists());
    outputs::prepare_dir(&dir, true, |n| n == "demo.json").unwrap();
    assert!(!dir.join("demo.json").exists());
    for f in ours {
        assert!(!dir.join(f).exists(), "{f} removed");
    }
    assert!(dir.join("mine.txt").exists() && dir.join("scene_notes.ply").exists());
}

#[test]
fn images_have_the_frame_size_and_mark_the_masks() {
    let (w, h) = (40u32, 30u32);
    let rgb = vec![100u8; (w * h * 3) as usize];
    let mask = Mask::from_fn(w, h, |x, y| (10..20).contains(&x) && (10..20).contains(&y));
    let item = render::OverlayItem { mask: &mask, bbox: Some([10.0, 10.0, 19.0, 19.0]), label: "0 cup 0.50".into() };
    let img = render::overlay(w, h, &rgb, &[item]);
    assert_eq!(img.dimensions(), (w, h));
    assert_eq!(img.get_pixel(15, 15).0, [159, 66, 89], "tinted inside: 0.55 grey + 0.45 palette");
    assert_eq!(img.get_pixel(10, 15).0, render::palette(0), "outline");
    assert_eq!(img.get_pixel(35, 25).0, [100, 100, 100], "untouched outside");
    // The label is drawn above the box: some pixels there changed.
    assert!((0..w).any(|x| img.get_pixel(x, 2).0 != [100, 100, 100]));

    let depth = seg3d_core::DepthImage::from_metres(4, 1, vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    let d = render::depth_colormap(&depth);
    assert_eq!(d.get_pixel(0, 0).0, [0, 0, 0], "invalid depth is black");
    assert_ne!(d.get_pixel(1, 0).0, d.get_pixel(3, 0).0);
    assert_eq!(seg3d::font::text_width("ab", 1), 12);
}

#[test]
fn the_view_frames_the_objects_in_their_colour_on_a_light_ground() {
    use seg3d_core::{DepthImage, Instance, Mask};
    use seg3d_lift::{LiftConfig, lift_frame};
    // A 64x48 camera looking at a wall 2 m away, with a 20x20 px box 1.5 m away (no colours).
    let camera = Camera::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
    let in_box = |u: u32, v: u32| (20..40).contains(&u) && (14..34).contains(&v);
    let depth: Vec<f32> = (0..48).flat_map(|v| (0..64).map(move |u| if in_box(u, v) { 1.5 } else { 2.0 })).collect();
    let depth = DepthImage::from_metres(64, 48, depth).unwrap();
    let instances = vec![Instance {
        mask: Mask::from_fn(64, 48, in_box),
        class_name: "box".into(),
        score: 0.9,
        bbox: None,
        label: None,
    }];
    let frame = lift_frame(&camera, &depth, None, &instances, &LiftConfig::default()).unwrap();
    let (w, h) = (64 * render::VIEW_SCALE, 48 * render::VIEW_SCALE);
    let img = render::oblique_view(&frame, w, h);
    assert_eq!(img.dimensions(), (w, h));
    let luma = |p: [u8; 3]| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
    assert!(luma(img.get_pixel(0, 0).0) > 200.0, "light ground: {:?}", img.get_pixel(0, 0).0);
    // Points without colour are grey 200 (luma 0.784): the object is drawn in its palette colour
    // at 0.55 + 0.45 * 0.784 = 0.903 of full strength.
    let l: f32 = (0.299 * 200.0 + 0.587 * 200.0 + 0.114 * 200.0) / 255.0;
    let shade = render::palette(0).map(|c| (c as f32 * (0.55 + 0.45 * l)) as u8);
    let cols: Vec<u32> = img.enumerate_pixels().filter(|(_, _, p)| p.0 == shade).map(|(x, _, _)| x).collect();
    assert!(!cols.is_empty(), "the object is drawn in {shade:?}");
    // Framed on the object: its span (4-96%, widened by half of it on each side: 2 x 0.92 of
    // the object) fills 90% of the width or height, so the object covers at least
    // 0.9 / (2 x 0.92) = 49% of the fitted direction; at least a third of the width even if
    // the height is the limit (the turned box is about as wide as high). Fitted to the whole
    // wall instead, the box (0.375 m of a 2.1 m wide wall) would cover under a fifth.
    let span = cols.iter().max().unwrap() - cols.iter().min().unwrap();
    assert!(span * 3 >= w, "the object spans {span} of {w} px");
}
