//! Same seed, same bytes of every file; another seed, other bytes; noise on or off does not
//! move the objects.

mod common;

use seg3d_synth::writer::{FILE_NAMES, encode};
use seg3d_synth::{SynthError, synthesize, write_scene};

#[test]
fn same_seed_gives_the_same_bytes_of_every_file() {
    for noise in [false, true] {
        let config = common::small_config(noise);
        let a = encode(&synthesize(&config, 7, 3).unwrap()).unwrap();
        let b = encode(&synthesize(&config, 7, 3).unwrap()).unwrap();
        assert_eq!(a.len(), FILE_NAMES.len());
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            assert!(x == y, "{name} differs between two runs with the same seed (noise {noise})");
        }
        // Through the file system too.
        let tmp = tempfile::tempdir().unwrap();
        write_scene(&tmp.path().join("a"), &synthesize(&config, 7, 3).unwrap(), false).unwrap();
        for (name, bytes) in &a {
            assert_eq!(&std::fs::read(tmp.path().join("a").join(name)).unwrap(), bytes, "{name} on disk");
        }
    }
}

#[test]
fn another_seed_or_scene_index_gives_other_bytes() {
    let config = common::small_config(true);
    let a = encode(&synthesize(&config, 7, 3).unwrap()).unwrap();
    for (seed, index) in [(8, 3), (7, 4)] {
        let b = encode(&synthesize(&config, seed, index).unwrap()).unwrap();
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            if *name == "camera.json" {
                // The intrinsics are the configuration's, the same for every scene.
                assert_eq!(x, y);
            } else {
                assert!(x != y, "{name} is identical for seed 7 scene 3 and seed {seed} scene {index}");
            }
        }
    }
}

#[test]
fn noise_changes_depth_and_colour_but_not_the_scene() {
    let clean = synthesize(&common::small_config(false), 11, 0).unwrap();
    let noisy = synthesize(&common::small_config(true), 11, 0).unwrap();
    assert_eq!(clean.scene, noisy.scene);
    assert_eq!(clean.clean.labels, noisy.clean.labels);
    assert_eq!(clean.ground_truth.objects, noisy.ground_truth.objects);
    assert_ne!(clean.depth_u16, noisy.depth_u16);
    assert_ne!(clean.color, noisy.color);
    let holes = |d: &[u16]| d.iter().filter(|&&x| x == 0).count();
    assert_eq!(holes(&clean.depth_u16), 0, "inside the room every ray hits something");
    assert!(holes(&noisy.depth_u16) > 0, "the noisy depth has holes");
}

#[test]
fn existing_files_are_not_overwritten_unless_asked() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("scene");
    let frame = synthesize(&common::small_config(false), 1, 0).unwrap();
    write_scene(&dir, &frame, false).unwrap();
    std::fs::write(dir.join("depth.png"), b"mine").unwrap();
    let other = synthesize(&common::small_config(false), 2, 0).unwrap();
    match write_scene(&dir, &other, false) {
        Err(SynthError::OutputExists { path }) => assert!(path.ends_with("color.png"), "{}", path.display()),
        other => panic!("expected OutputExists, got {other:?}"),
    }
    assert_eq!(std::fs::read(dir.join("depth.png")).unwrap(), b"mine", "left untouched");
    write_scene(&dir, &other, true).unwrap();
    let written = encode(&other).unwrap();
    for (name, bytes) in written {
        assert_eq!(std::fs::read(dir.join(name)).unwrap(), bytes, "{name} replaced");
    }
}
