//! `viewer.html` in a real browser: headless Chromium (driven over the
//! DevTools protocol, see `browser/mod.rs`) loads the page written for a
//! ray-cast scene (three objects on a floor before a wall), with every host
//! name unresolvable and the page's own Content-Security-Policy forbidding
//! any load, and
//! - the page reports no error, warning or blocked request (it collects
//!   `window.onerror`, rejected promises, `console.error`/`warn` and CSP
//!   violations into `#errors`), nor does the browser's console; the page
//!   ran to its end and put every written point on the GPU;
//! - a screenshot shows each object in its instance colour under its
//!   points, and the background under the wall's and floor's;
//! - unticking "background" leaves those background pixels empty and the
//!   objects as they were;
//! - a click on an object shows one of its points (coordinates within the
//!   4 decimals shown) and its label; a click on the wall shows
//!   "background"; a click on empty space shows no point.
//!
//! Chromium is required: without it the test fails and says how to install
//! it (`SEG3D_SKIP_BROWSER=1` skips it; `SEG3D_CHROMIUM` names the binary).
//! `SEG3D_VIEWER_SCREENSHOT=path.png` keeps a copy of the first screenshot.

mod browser;
#[path = "../../seg3d-lift/tests/common/mod.rs"]
mod common;

use common::Shape;
use nalgebra::Vector3;
use seg3d_core::{Camera, ColorImage, DepthImage, DepthKind, Instance, Mask};
use seg3d_lift::{LiftConfig, LiftedFrame, lift_frame};
use seg3d_viewer::{InitialView, ViewerOptions, ViewerScene, instance_color, write_viewer_html};

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 800;

/// Three objects on a floor before a wall, seen by a 320x240 camera, each
/// surface in its own colour pattern.
fn scene() -> LiftedFrame {
    let camera = Camera::pinhole(320, 240, 280.0, 280.0, 159.5, 119.5);
    let shapes = [
        Shape::Box { center: [-0.45, 0.2, 1.6], half: [0.12, 0.15, 0.08], yaw: 0.5 },
        Shape::Sphere { center: [0.0, 0.22, 1.5], radius: 0.13 },
        Shape::CylinderY { center: [0.45, 0.17, 1.45], radius: 0.09, half_height: 0.18 },
        Shape::Rect { center: [0.0, 0.35, 1.8], u_axis: [1.0, 0.0, 0.0], v_axis: [0.0, 0.0, 1.0], half: [2.0, 1.0] },
        Shape::Wall { z0: 2.6 },
    ];
    let r = common::render(&camera, &shapes, DepthKind::Z);
    let mut rgb = Vec::with_capacity(320 * 240 * 3);
    for v in 0..240u32 {
        for u in 0..320u32 {
            let checker = ((u / 16) + (v / 16)) % 2 == 0;
            rgb.extend(match r.id[(v * 320 + u) as usize] {
                3 => [150, 110, 70],             // floor: wood
                4 if checker => [205, 200, 190], // wall: light tiles
                4 => [170, 165, 155],
                _ => [255, 255, 255], // objects (drawn in instance colours)
            });
        }
    }
    let color = ColorImage::from_rgb8(320, 240, rgb).unwrap();
    let depth = DepthImage::from_metres(320, 240, r.depth.clone()).unwrap();
    let instances: Vec<Instance> = ["box", "ball", "can"]
        .iter()
        .enumerate()
        .map(|(k, name)| Instance {
            mask: Mask::new(320, 240, r.mask_of(k as i32)).unwrap(),
            class_name: name.to_string(),
            score: 0.9 - 0.05 * k as f32,
            bbox: None,
            label: None,
        })
        .collect();
    lift_frame(&camera, &depth, Some(color.view()), &instances, &LiftConfig::default()).unwrap()
}

/// Where three.js draws `p` with the page's first view: a perspective
/// camera at `eye` looking at `target` (`lookAt` with `up`), pixel (column,
/// row) of a `WIDTH` x `HEIGHT` window.
fn project(view: &InitialView, p: [f64; 3]) -> Option<(f64, f64)> {
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    let z = (v(view.eye) - v(view.target)).normalize();
    let x = v(view.up).cross(&z).normalize();
    let y = z.cross(&x);
    let d = v(p) - v(view.eye);
    let (cx, cy, cz) = (d.dot(&x), d.dot(&y), d.dot(&z));
    if cz >= 0.0 {
        return None;
    }
    let t = (view.vertical_fov_deg.to_radians() / 2.0).tan();
    let ndc_x = cx / -cz / (t * WIDTH as f64 / HEIGHT as f64);
    let ndc_y = cy / -cz / t;
    Some(((ndc_x + 1.0) / 2.0 * WIDTH as f64, (1.0 - ndc_y) / 2.0 * HEIGHT as f64))
}

fn near(a: [u8; 3], b: [u8; 3], tol: u8) -> bool {
    (0..3).all(|k| a[k].abs_diff(b[k]) <= tol)
}

/// Distance from `p` to the segment `a`-`b`, pixels.
fn to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let t = (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / (dx * dx + dy * dy).max(1e-12)).clamp(0.0, 1.0);
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

fn text_between<'a>(html: &'a str, start: &str, end: &str) -> Option<&'a str> {
    let i = html.find(start)? + start.len();
    Some(&html[i..i + html[i..].find(end)?])
}

/// What may be drawn over a cloud's points in the first view; the pixel
/// checks leave these places out.
struct Obstructions {
    /// Panels and labels, as the page reported them (whole pixels).
    overlays: Vec<[f64; 4]>,
    /// Projected box edges.
    edges: Vec<((f64, f64), (f64, f64))>,
    /// Per pixel: the object whose points may cover it, `NONE`, or `MANY`.
    owner: Vec<u8>,
}

const NONE: u8 = u8::MAX;
const MANY: u8 = u8::MAX - 1;

impl Obstructions {
    fn new(frame: &LiftedFrame, view: &InitialView, overlays: Vec<[f64; 4]>) -> Obstructions {
        let mut edges = Vec::new();
        for inst in &frame.instances {
            let obb = drawn_box(inst);
            let corner = |i: usize| {
                let mut c = Vector3::from(obb.center);
                for k in 0..3 {
                    c += Vector3::from(obb.axes[k]) * (if i >> k & 1 == 1 { 0.5 } else { -0.5 } * obb.extents[k]);
                }
                project(view, [c.x, c.y, c.z]).unwrap()
            };
            for i in 0..8 {
                for k in 0..3 {
                    if i >> k & 1 == 0 {
                        edges.push((corner(i), corner(i | 1 << k)));
                    }
                }
            }
        }
        // A point is drawn as a square 1.5 pixel footprints wide: 1.5 * 800 /
        // 240 = 5 px at the camera's distance, so its corners reach 3.6 px from
        // its centre; 6 px also covers a point up to 1.6 times nearer the eye.
        const REACH: i64 = 6;
        let mut owner = vec![NONE; (WIDTH * HEIGHT) as usize];
        for (k, inst) in frame.instances.iter().enumerate() {
            for p in inst.cloud.points() {
                let Some((u, v)) = project(view, p.map(f64::from)) else { continue };
                for y in (v as i64 - REACH).max(0)..=(v as i64 + REACH).min(HEIGHT as i64 - 1) {
                    for x in (u as i64 - REACH).max(0)..=(u as i64 + REACH).min(WIDTH as i64 - 1) {
                        let o = &mut owner[(y * WIDTH as i64 + x) as usize];
                        *o = if *o == NONE || *o == k as u8 { k as u8 } else { MANY };
                    }
                }
            }
        }
        Obstructions { overlays, edges, owner }
    }

    /// Whether pixel `uv` is clear of overlays and box edges and its points
    /// can only come from `owner` (an object index, or `NONE` for the
    /// background).
    fn clear_for(&self, (u, v): (f64, f64), owner: u8) -> bool {
        let (x, y) = (u.floor(), v.floor());
        // Overlays: 1 px more around them for their antialiased rims.
        let under_overlay = self
            .overlays
            .iter()
            .any(|r| x + 1.0 > r[0] - 1.0 && x < r[2] + 1.0 && y + 1.0 > r[1] - 1.0 && y < r[3] + 1.0);
        // Box edges: 2.5 px wide with a 1 px antialiased rim, so within 2.25 px
        // of the projected edge; 3 px allows for our projection and the GPU's
        // differing by under half a pixel.
        let under_edge = self.edges.iter().any(|&(a, b)| to_segment((u, v), a, b) <= 3.0);
        !under_overlay && !under_edge && self.owner[(y as u32 * WIDTH + x as u32) as usize] == owner
    }
}

/// The box the page draws for an instance: the one standing on the support plane where its
/// size was measured, else the PCA box of its visible surface.
fn drawn_box(inst: &seg3d_lift::LiftedInstance) -> seg3d_lift::Obb {
    inst.size.as_ref().and_then(|s| s.measured().and(s.support_box())).unwrap_or_else(|| inst.measurements.unwrap().obb)
}

fn on_screen((u, v): (f64, f64)) -> bool {
    u >= 0.0 && v >= 0.0 && u < WIDTH as f64 && v < HEIGHT as f64
}

/// For each cloud point that projects on screen clear of obstructions:
/// its projection and the colour the screenshot shows there.
fn pixels_under<'a>(
    img: &'a image::RgbImage,
    view: &'a InitialView,
    obs: &'a Obstructions,
    points: &'a [[f32; 3]],
    owner: u8,
) -> impl Iterator<Item = ([f32; 3], (f64, f64), [u8; 3])> + 'a {
    points.iter().filter_map(move |p| {
        let uv = project(view, p.map(f64::from))?;
        (on_screen(uv) && obs.clear_for(uv, owner)).then(|| (*p, uv, img.get_pixel(uv.0 as u32, uv.1 as u32).0))
    })
}

/// A point and where it projects.
type Shown = ([f32; 3], (f64, f64));

/// Checks that every clear pixel under each object's points shows its
/// colour; returns, per object, the clear points that do.
fn check_objects(
    img: &image::RgbImage,
    frame: &LiftedFrame,
    view: &InitialView,
    obs: &Obstructions,
) -> Vec<Vec<Shown>> {
    let mut shown = Vec::new();
    for (k, inst) in frame.instances.iter().enumerate() {
        // The pixel under a clear point is covered by that point's square (a
        // square never under 1 px, centred on it) or by a nearer point of the
        // same object, drawn in the instance colour as given: the page draws
        // unlit and writes its output unconverted, so the byte goes to the GPU
        // as c / 255 and comes back as c, within 1 for a GPU that truncates
        // instead of rounding.
        let color = instance_color(k);
        let under: Vec<_> = pixels_under(img, view, obs, inst.cloud.points(), k as u8).collect();
        let wrong: Vec<_> = under.iter().filter(|(_, _, c)| !near(*c, color, 1)).collect();
        eprintln!("{}: {} of {} clear points show {color:?}", inst.class_name, under.len() - wrong.len(), under.len());
        // Most of each object must be clear on screen for this to say anything.
        assert!(
            under.len() * 2 > inst.cloud.len(),
            "{}: only {} of {} points clear on screen",
            inst.class_name,
            under.len(),
            inst.cloud.len()
        );
        assert!(
            wrong.is_empty(),
            "{}: pixels under its points not in its colour {color:?}: {:?}",
            inst.class_name,
            &wrong[..wrong.len().min(5)]
        );
        shown.push(under.into_iter().map(|(p, uv, _)| (p, uv)).collect());
    }
    shown
}

// Long on purpose (issue 27): one browser session, step by step, each step on the page the
// previous one left (1. load, 2. show, 3. untick, 4. pick, 5. labels); split up, that order
// would be hidden.
#[test]
fn viewer_loads_shows_toggles_and_picks_in_headless_chromium() {
    let Some(bin) = browser::chromium("viewer_loads_shows_toggles_and_picks_in_headless_chromium") else {
        return;
    };
    let frame = scene();
    for inst in &frame.instances {
        assert!(inst.cloud.len() > 1000, "{} has only {} points", inst.class_name, inst.cloud.len());
    }
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("viewer.html");
    let options = ViewerOptions { title: "seg3d viewer test: box, ball, can".into(), ..Default::default() };
    let summary = write_viewer_html(&page, &ViewerScene::from_frame(&frame), &options, false).unwrap();
    let total = frame.background.len() + frame.instances.iter().map(|i| i.cloud.len()).sum::<usize>();
    assert_eq!((summary.stride, summary.points), (1, total));
    let view = summary.initial_view;
    let html = std::fs::read_to_string(&page).unwrap();
    let data: serde_json::Value = serde_json::from_str(
        text_between(&html, "<script type=\"application/json\" id=\"seg3d-data\">", "</script>").unwrap(),
    )
    .unwrap();
    let clear: [u8; 3] = serde_json::from_value(data["clear_color"].clone()).unwrap();

    // 1. It loads, without a complaint from the page or the browser.
    let mut b = browser::Browser::launch(&bin, WIDTH, HEIGHT);
    let root = "document.documentElement.dataset";
    b.open(&page, &format!("{root}.seg3dViewer === 'ready' || document.getElementById('errors').textContent"));
    let errors = b.eval("document.getElementById('errors').textContent");
    assert_eq!(errors, "", "the page reported errors");
    assert_eq!(b.eval(&format!("{root}.seg3dViewer")), "ready");
    eprintln!("browser log:\n{}", b.log.join("\n"));
    let complaints: Vec<&String> = b
        .log
        .iter()
        .filter(|l| l.starts_with("error") || l.starts_with("exception") || l.starts_with("console.error"))
        .collect();
    assert!(complaints.is_empty(), "the browser logged errors: {complaints:?}");
    assert_eq!(b.eval(&format!("{root}.seg3dPoints")), total.to_string(), "points drawn by the page");
    assert_eq!(b.eval("[innerWidth, innerHeight]"), serde_json::json!([WIDTH, HEIGHT]));

    // 2. It shows every object in its colour, and the background.
    let overlays: Vec<[f64; 4]> = serde_json::from_str(
        b.eval(&format!("{root}.seg3dOverlays")).as_str().expect("the page reported its overlays"),
    )
    .unwrap();
    assert_eq!(overlays.len(), 2 + frame.instances.len(), "two panels and a label per object: {overlays:?}");
    let obs = Obstructions::new(&frame, &view, overlays);
    let img = b.screenshot();
    if let Some(keep) = std::env::var_os("SEG3D_VIEWER_SCREENSHOT") {
        img.save(keep).unwrap();
    }
    assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
    let shown = check_objects(&img, &frame, &view, &obs);
    // The pixel under a clear wall or floor point is likewise covered by
    // its square or a nearer background point: not the page's clear colour,
    // nor an instance colour.
    let colors: Vec<[u8; 3]> = (0..frame.instances.len()).map(instance_color).collect();
    let bg: Vec<_> = pixels_under(&img, &view, &obs, frame.background.points(), NONE).collect();
    let bare: Vec<_> = bg.iter().filter(|(_, _, c)| *c == clear || colors.iter().any(|&o| near(*c, o, 1))).collect();
    eprintln!("background: {} of {} clear points drawn", bg.len() - bare.len(), bg.len());
    // The first view looks at the objects from 25 degrees aside and 15 above, so
    // much of the wall and floor falls off screen; a quarter is still ~17,000 points.
    assert!(
        bg.len() * 4 > frame.background.len(),
        "only {} of {} background points clear on screen",
        bg.len(),
        frame.background.len()
    );
    assert!(
        bare.is_empty(),
        "background pixels in the clear colour {clear:?} or an instance colour: {:?}",
        &bare[..bare.len().min(5)]
    );

    // 3. Unticking "background" clears exactly those pixels.
    b.eval("document.getElementById('show-background').click()");
    let hidden = b.screenshot();
    let left: Vec<_> =
        pixels_under(&hidden, &view, &obs, frame.background.points(), NONE).filter(|(_, _, c)| *c != clear).collect();
    assert!(left.is_empty(), "background still drawn with the toggle off: {:?}", &left[..left.len().min(5)]);
    check_objects(&hidden, &frame, &view, &obs);
    b.eval("document.getElementById('show-background').click()");

    // 4. Picking. A click hits the nearest point along the ray within 4 px
    // of the cursor; the page prints the point's coordinates with 4
    // decimals (within 5e-5 m of the f32 value).
    let pick_text = |b: &mut browser::Browser, (u, v): (f64, f64)| -> String {
        b.click(u.floor() + 0.5, v.floor() + 0.5);
        b.eval("document.getElementById('picked').textContent").as_str().unwrap().to_string()
    };
    let coords = |text: &str| -> [f64; 3] {
        let line = text.lines().nth(1).unwrap_or_else(|| panic!("no coordinates in {text:?}"));
        let w: Vec<&str> = line.split_whitespace().collect();
        assert_eq!((w[0], w[2], w[4], w[6]), ("x", "y", "z", "m"), "{line}");
        [w[1], w[3], w[5]].map(|x| x.parse().unwrap())
    };
    for (k, inst) in frame.instances.iter().enumerate() {
        // The clear point nearest the middle of the object's clear points on screen.
        let pts = &shown[k];
        let mid =
            pts.iter().fold((0.0, 0.0), |a, (_, uv)| (a.0 + uv.0 / pts.len() as f64, a.1 + uv.1 / pts.len() as f64));
        let (_, at) = pts.iter().min_by(|a, b| dist(a.1, mid).total_cmp(&dist(b.1, mid))).unwrap();
        let text = pick_text(&mut b, *at);
        let label = format!("{} {} {:.2}", inst.index, inst.class_name, inst.score);
        assert_eq!(text.lines().next(), Some(label.as_str()), "clicked {} at {at:?}: {text:?}", inst.class_name);
        let c = coords(&text);
        let hit = inst.cloud.points().iter().find(|p| (0..3).all(|i| (p[i] as f64 - c[i]).abs() <= 5.001e-5));
        let hit = hit.unwrap_or_else(|| panic!("{:?} is no point of {}", c, inst.class_name));
        let uv = project(&view, hit.map(f64::from)).unwrap();
        // Within 4 px at the target's distance: up to 4 * 1.6 px for a point
        // 1.6 times nearer (see REACH), plus the half pixel we clicked off.
        assert!(dist(uv, *at) <= 4.0 * 1.6 + 0.71, "picked {hit:?} at {uv:?}, clicked {at:?}");
    }
    let (_, wall_at, _) = *bg
        .iter()
        .find(|(p, uv, _)| {
            p[2] > 2.5 && obs.clear_for((uv.0, uv.1 - 10.0), NONE) && obs.clear_for((uv.0, uv.1 + 10.0), NONE)
        })
        .unwrap();
    let text = pick_text(&mut b, wall_at);
    assert_eq!(text.lines().next(), Some("background"), "{text:?}");
    assert!(coords(&text)[2] > 2.5, "{text:?}");
    // Empty space: a clear-coloured pixel with no projected point within 20 px.
    let all: Vec<(f64, f64)> = frame
        .instances
        .iter()
        .flat_map(|i| i.cloud.points())
        .chain(frame.background.points())
        .filter_map(|p| project(&view, p.map(f64::from)))
        .collect();
    let mut near_a_point = vec![false; (WIDTH * HEIGHT) as usize];
    for (u, v) in all {
        for y in (v as i64 - 20).max(0)..=(v as i64 + 20).min(HEIGHT as i64 - 1) {
            for x in (u as i64 - 20).max(0)..=(u as i64 + 20).min(WIDTH as i64 - 1) {
                near_a_point[(y * WIDTH as i64 + x) as usize] = true;
            }
        }
    }
    let empty = (0..WIDTH * HEIGHT)
        .map(|i| ((i % WIDTH) as f64, (i / WIDTH) as f64))
        .find(|&(u, v)| {
            !near_a_point[(v as u32 * WIDTH + u as u32) as usize]
                && obs.clear_for((u, v), NONE)
                && img.get_pixel(u as u32, v as u32).0 == clear
        })
        .expect("somewhere on screen with no point");
    assert_eq!(pick_text(&mut b, empty), "no point under the cursor");
    // 5. Each label shows the object's measured size (the one report.json and the demo table
    // give), with its uncertainty; the side panel says what the sizes and boxes are.
    let labels = b.eval("JSON.stringify([...document.querySelectorAll('.label')].map((e) => e.textContent))");
    let labels: Vec<String> = serde_json::from_str(labels.as_str().unwrap()).unwrap();
    assert_eq!(labels.len(), frame.instances.len(), "{labels:?}");
    let mut sized = 0;
    for (inst, label) in frame.instances.iter().zip(&labels) {
        let head = format!("{} {} {:.2}", inst.index, inst.class_name, inst.score);
        assert!(label.starts_with(&head), "label {label:?} of {head}");
        match inst.size.as_ref().and_then(|s| s.measured()) {
            Some(m) => {
                let [w, h, d] = m.whd_mm;
                let text = format!("{w:.0} × {h:.0} × {d:.0} mm ± ");
                assert!(label.contains(&text), "label {label:?} lacks the measured size {text:?}");
                sized += 1;
            }
            None => assert!(label.contains("visible PCA box"), "label {label:?} does not name its box"),
        }
    }
    assert!(sized > 0, "no object of the test scene had its size measured: {labels:?}");
    let measurement = b.eval("document.getElementById('measurement').textContent");
    let measurement = measurement.as_str().unwrap();
    assert!(measurement.contains("gravity-aligned size on the support plane"), "{measurement}");
    let note = b.eval("document.getElementById('note').textContent");
    assert!(note.as_str().unwrap().contains("coordinates in the camera frame"), "{note}");
    let errors = b.eval("document.getElementById('errors').textContent");
    assert_eq!(errors, "", "the page reported errors while used");
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}
