//! `perimpact render`: the VTU reader against the engine's own state, the picture against
//! closed-form fields, and the errors for bad inputs.

use crate::common::{STEEL, scene};
use glam::DVec3;
use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::output::FieldView;
use perimpact::render::{
    BOTTOM, FrameChoice, HIGHLIGHT, Highlight, RenderOptions, RenderRequest, Section, TOP, View, read_pvd, read_vtu,
    render,
};
use perimpact::sim::Simulation;
use resvg::tiny_skia::Pixmap;
use std::path::{Path, PathBuf};

const DX: f64 = 1e-3;
/// The block: 8 x 6 x 3 particles of spacing 1 mm, centres at (i + 1/2) DX.
const CELLS: (usize, usize, usize) = (8, 6, 3);
const CENTER: DVec3 = DVec3::new(4e-3, 3e-3, 1.5e-3);

/// A steel block spinning at `omega` (rad/s) about CENTER, with VTU output every 4 steps.
fn spinning_block(omega: DVec3) -> String {
    format!(
        r#"Scene(
    name: "render",
    materials: {{ {STEEL} }},
    bodies: [Body(
        name: "block",
        material: "steel",
        shape: Box(min: (0.0, 0.0, 0.0), max: ({}, {}, {})),
        spacing: {DX},
        horizon_factor: 3.015,
        initial_velocity: [Rotation(center: ({}, {}, {}), angular_velocity: ({}, {}, {}))],
    )],
    solver: Solver(end_time: 4e-7, time_step: 5e-8),
    output: Output(vtu: true, frame_interval: 2e-7),
)"#,
        CELLS.0 as f64 * DX,
        CELLS.1 as f64 * DX,
        CELLS.2 as f64 * DX,
        CENTER.x,
        CENTER.y,
        CENTER.z,
        omega.x,
        omega.y,
        omega.z
    )
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perimpact-render-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the spinning block to its end with output into `dir`; the finished simulation.
fn run_into(dir: &Path, omega: DVec3) -> Simulation {
    let registry = MaterialRegistry::with_builtin();
    let scene = scene(&spinning_block(omega), &registry).unwrap();
    let mut sim = build(
        "test.ron",
        &scene,
        &registry,
        &RunOptions { output_dir: Some(dir.to_path_buf()), threads: 1, share: None },
    )
    .unwrap();
    sim.run(|_| {}).unwrap();
    sim
}

fn pixel(png: &Pixmap, (x, y): (f64, f64)) -> [u8; 3] {
    let p = png.pixel(x.floor() as u32, y.floor() as u32).unwrap_or_else(|| panic!("pixel ({x}, {y}) outside"));
    assert_eq!(p.alpha(), 255);
    [p.red(), p.green(), p.blue()]
}

#[test]
fn frames_read_back_bitwise_equal_to_the_simulation_state() {
    let dir = temp_dir("roundtrip");
    let sim = run_into(&dir, DVec3::new(0.0, 0.0, 2e4));
    let collection = read_pvd(&dir.join("render.pvd")).unwrap();
    // Frames at t = 0, 2e-7 and 4e-7 s (frame_interval 2e-7 over end_time 4e-7).
    assert_eq!(collection.frames.len(), 3);
    let last = read_vtu(&collection.frames[2].1).unwrap();
    let points = sim.points();
    let n = CELLS.0 * CELLS.1 * CELLS.2;
    assert_eq!((last.positions.len(), points.len()), (n, n));
    let view = FieldView::from_world(&sim.world);
    let velocity = last.array("velocity").unwrap();
    let von_mises = last.scalar_field("von_mises").unwrap();
    let body = last.scalar_field("body").unwrap();
    for i in 0..n {
        assert_eq!(last.positions[i].to_array().map(f64::to_bits), points.position[i].to_array().map(f64::to_bits));
        assert_eq!(velocity.values[3 * i..3 * i + 3], points.velocity[i].to_array());
        assert_eq!(von_mises[i].to_bits(), view.scalar("von_mises", i).unwrap().to_bits());
        assert_eq!(body[i], points.body[i] as f64);
    }
    // The block is deforming (spin stretches it), so the comparison is not of zeros.
    assert!(von_mises.iter().any(|v| *v > 0.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_fastest_particle_is_drawn_in_the_top_colour_and_the_slowest_in_the_bottom() {
    let dir = temp_dir("spin");
    let omega = 2e4;
    run_into(&dir, DVec3::new(0.0, 0.0, omega));
    let out = dir.join("speed.png");
    let mut options = RenderOptions::new("velocity");
    options.width = 500;
    let request =
        RenderRequest { input: dir.clone(), frame: Some(FrameChoice::Index(0)), options, out: Some(out.clone()) };
    let rendered = render(&request).unwrap();
    let png = Pixmap::decode_png(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!((png.width(), rendered.picture.width), (500, 500));
    let first = png.pixel(0, 0).unwrap();
    assert!((0..png.height()).any(|y| (0..png.width()).any(|x| png.pixel(x, y).unwrap() != first)), "one colour");

    // At t = 0 the speed is the rigid spin's |omega x (X - c)| = omega r, r the distance from
    // the axis: largest at the four corners of the block, smallest at the four particles
    // nearest the centre of each layer.
    let frame = read_vtu(&rendered.frame_file).unwrap();
    let speed = frame.scalar_field("velocity").unwrap();
    let r = |i: usize| (frame.positions[i] - CENTER).truncate().length();
    for (i, s) in speed.iter().enumerate() {
        assert!((s - omega * r(i)).abs() <= 1e-9 * omega * 5e-3, "particle {i}: {s} vs {}", omega * r(i));
    }
    let by_r = |a: &usize, b: &usize| r(*a).total_cmp(&r(*b));
    let fastest = (0..speed.len()).max_by(by_r).unwrap();
    let slowest = (0..speed.len()).min_by(by_r).unwrap();
    // Disc radius: spacing / sqrt(2) with the spacing DX found from the nearest neighbours.
    assert!((rendered.picture.radius - DX / 2f64.sqrt()).abs() < 1e-12 * DX, "{}", rendered.picture.radius);
    let projection = rendered.picture.projection;
    assert_eq!(pixel(&png, projection.pixel(frame.positions[fastest])), TOP);
    assert_eq!(pixel(&png, projection.pixel(frame.positions[slowest])), BOTTOM);
    // Top view: +x to the right, +y up the picture.
    let (a, b) = (projection.pixel(DVec3::ZERO), projection.pixel(DVec3::new(1e-3, 1e-3, 0.0)));
    assert!(b.0 > a.0 && b.1 < a.1, "{a:?} {b:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn near_particles_cover_far_ones_a_section_keeps_one_layer_and_highlights_show_through() {
    let dir = temp_dir("painter");
    // Spin about x: v_y = -omega (z - c_z), so in the top view the near (top) layer has the
    // smallest v_y and the far (bottom) layer the largest.
    run_into(&dir, DVec3::new(2e4, 0.0, 0.0));
    let frame_file = read_pvd(&dir.join("render.pvd")).unwrap().frames[0].1.clone();
    let frame = read_vtu(&frame_file).unwrap();
    let top_z = frame.positions.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
    let bottom_z = frame.positions.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let vy = frame.scalar_field("velocity.y").unwrap();
    // The colour limits of the whole block, also for the section (whose layer has one value).
    let range = vy.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
    assert!((range.0 + 2e4 * DX).abs() < 1e-9 && (range.1 - 2e4 * DX).abs() < 1e-9, "{range:?}");
    // A highlighted far layer is drawn over the near one, in the highlight colour.
    let far_layer = Highlight::parse("velocity.y>10").unwrap();
    let cases =
        [(None, None, BOTTOM, top_z), (Some(bottom_z), None, TOP, bottom_z), (None, Some(far_layer), HIGHLIGHT, top_z)];
    for (section, highlight, expected, layer_z) in cases {
        let highlighting = highlight.is_some();
        let mut options = RenderOptions::new("velocity.y");
        options.range = Some(range);
        options.highlight = highlight;
        options.view = View::Top;
        // Default thickness: one spacing (the estimate from the nearest neighbours), one layer.
        options.section = section.map(|z| Section { axis: 2, value: z, thickness: None });
        let out = dir.join("vy.png");
        let request = RenderRequest { input: frame_file.clone(), frame: None, options, out: Some(out.clone()) };
        let rendered = render(&request).unwrap();
        let png = Pixmap::decode_png(&std::fs::read(&out).unwrap()).unwrap();
        let layer: Vec<DVec3> = frame.positions.iter().copied().filter(|p| p.z == layer_z).collect();
        assert_eq!(layer.len(), CELLS.0 * CELLS.1);
        assert_eq!(rendered.picture.drawn, if section.is_some() { layer.len() } else { frame.positions.len() });
        assert_eq!(rendered.picture.highlighted, if highlighting { layer.len() } else { 0 });
        for p in layer {
            assert_eq!(pixel(&png, rendered.picture.projection.pixel(p)), expected, "particle at {p}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_inputs_are_errors_that_say_what_is_wrong() {
    let dir = temp_dir("bad");
    run_into(&dir, DVec3::new(0.0, 0.0, 2e4));
    let request = |input: PathBuf, field: &str, frame: Option<FrameChoice>| RenderRequest {
        input,
        frame,
        options: RenderOptions::new(field),
        out: Some(dir.join("x.png")),
    };
    let missing = dir.join("no_such_run");
    let e = render(&request(missing.clone(), "von_mises", None)).err().unwrap();
    assert!(e.contains(&missing.display().to_string()) && e.contains("no such"), "{e}");

    let e = render(&request(dir.clone(), "damage", None)).err().unwrap();
    for name in ["'damage'", "von_mises", "pressure", "velocity.x", "displacement", "body"] {
        assert!(e.contains(name), "{name} missing from: {e}");
    }
    let e = render(&request(dir.clone(), "von_mises", Some(FrameChoice::Index(3)))).err().unwrap();
    assert!(e.contains("--frame 3") && e.contains("3 frames"), "{e}");
    assert!(View::parse("diagonal").err().unwrap().contains("top, front or side"));
    assert!(Highlight::parse("damage=0.5").is_err() && Highlight::parse(">0.5").is_err());
    assert!(Section::parse("w=1").is_err() && Section::parse("z=1,thickness=-1").is_err());
    assert_eq!(
        Section::parse("y=2e-3,thickness=1e-3").unwrap(),
        Section { axis: 1, value: 2e-3, thickness: Some(1e-3) }
    );

    // A truncated frame and a foreign file: errors naming the file, no panic.
    let frame = dir.join("frames/render_00000.vtu");
    let text = std::fs::read_to_string(&frame).unwrap();
    let cut = dir.join("cut.vtu");
    for keep in [text.len() / 3, text.len() / 2, text.len() - 40] {
        std::fs::write(&cut, &text[..keep]).unwrap();
        let e = read_vtu(&cut).err().unwrap();
        assert!(e.starts_with(&cut.display().to_string()) && e.contains("truncated"), "{e}");
    }
    // One base64 character of the positions dropped: the size header no longer matches.
    let start = text.find("Name=\"Points\"").unwrap();
    let data = start + text[start..].find('>').unwrap() + 1;
    std::fs::write(&cut, format!("{}{}", &text[..data + 8], &text[data + 12..])).unwrap();
    let e = read_vtu(&cut).err().unwrap();
    assert!(e.contains("DataArray 'Points'"), "{e}");
    let foreign = dir.join("render.vtu");
    std::fs::copy(dir.join("render.pvd"), &foreign).unwrap();
    let e = read_vtu(&foreign).err().unwrap();
    assert!(e.contains("render.vtu") && e.contains("not a VTK unstructured grid"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_command_writes_the_default_file_and_rejects_a_bad_view() {
    let dir = temp_dir("cli");
    run_into(&dir, DVec3::new(0.0, 0.0, 2e4));
    let perimpact = || std::process::Command::new(env!("CARGO_BIN_EXE_perimpact"));
    let ok = perimpact().args(["render", dir.to_str().unwrap(), "--width", "320"]).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    // Default: <run folder>/<stem>_<frame>_<field>.png, the last frame (2) and von_mises.
    let png = Pixmap::decode_png(&std::fs::read(dir.join("render_00002_von_mises.png")).unwrap()).unwrap();
    assert_eq!(png.width(), 320);
    let bad = perimpact().args(["render", dir.to_str().unwrap(), "--view", "diagonal"]).output().unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    // The values are clap's to check, and listed in `--help`.
    assert!(
        stderr.contains("invalid value 'diagonal' for '--view <VIEW>'")
            && stderr.contains("[possible values: top, front, side]"),
        "{stderr}"
    );
    let help = perimpact().args(["render", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("[possible values: top, front, side]"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Frames are zlib-compressed by default (`compress_frames: false` writes them plain): every
/// frame of the two runs reads back to the same points, arrays and cells, each carries its time
/// as `TimeValue` equal to the PVD's, and the compressed file is the smaller.
#[test]
fn a_compressed_frame_reads_back_equal_to_the_uncompressed_one_with_its_time() {
    let omega = DVec3::new(0.0, 0.0, 2e4);
    let (zlib_dir, plain_dir) = (temp_dir("zlib"), temp_dir("plain"));
    let registry = MaterialRegistry::with_builtin();
    run_into(&zlib_dir, omega);
    let plain =
        scene(&spinning_block(omega).replace("vtu: true,", "vtu: true, compress_frames: false,"), &registry).unwrap();
    build("test.ron", &plain, &registry, &RunOptions { output_dir: Some(plain_dir.clone()), threads: 1, share: None })
        .unwrap()
        .run(|_| {})
        .unwrap();
    let (zlib, plain) =
        (read_pvd(&zlib_dir.join("render.pvd")).unwrap(), read_pvd(&plain_dir.join("render.pvd")).unwrap());
    assert_eq!(zlib.frames.len(), 3);
    for ((t, zlib_file), (_, plain_file)) in zlib.frames.iter().zip(&plain.frames) {
        let (zlib_text, plain_text) =
            (std::fs::read_to_string(zlib_file).unwrap(), std::fs::read_to_string(plain_file).unwrap());
        assert!(zlib_text.contains("compressor=\"vtkZLibDataCompressor\"") && !plain_text.contains("compressor"));
        assert!(zlib_text.len() < plain_text.len(), "{} vs {} bytes", zlib_text.len(), plain_text.len());
        let (mut a, b) = (read_vtu(zlib_file).unwrap(), read_vtu(plain_file).unwrap());
        assert_eq!(a.time, Some(*t));
        a.file = b.file.clone();
        assert_eq!(a, b);
        assert_eq!(a.cell_types, vec![1u8; CELLS.0 * CELLS.1 * CELLS.2]);
    }
    std::fs::remove_dir_all(&zlib_dir).unwrap();
    std::fs::remove_dir_all(&plain_dir).unwrap();
}
