//! Particle bodies from files: a lattice filled inside a Gmsh tet mesh, and the points of a
//! point file (CSV or VTU) with their volumes. Each is checked against the same body made from
//! a shape (the same particles, and bitwise the same run) or against the solid's own
//! closed-form containment.

use glam::{DMat3, DVec3};
use perimpact::fe::{element::TetKind, gmsh::write_msh, mesh::mesh};
use perimpact::geometry::{Shape, TetSolid, fill, fill_box};
use perimpact::material::MaterialRegistry;
use perimpact::scene::load_scene;
use perimpact::{RunOptions, Simulation, build};
use std::path::{Path, PathBuf};

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perimpact-body-sources-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// An L-shaped solid (a 4 x 3 x 2 mm block less a 2 x 2 mm notch through its height) whose
/// faces lie on the 1 mm mesh grid, so the built-in mesher's tets fill it exactly.
fn l_shape() -> Shape {
    Shape::Difference {
        base: Box::new(Shape::Box { min: DVec3::ZERO, max: DVec3::new(0.004, 0.003, 0.002) }),
        subtract: vec![Shape::Box { min: DVec3::new(0.002, 0.001, -0.001), max: DVec3::new(0.005, 0.004, 0.003) }],
    }
}

/// A scene of one spinning steel body given by `source` (the RON of its shape, mesh or points
/// fields), written to `dir`; the body is `spacing` 0.5 mm.
fn write_scene(dir: &Path, source: &str) -> PathBuf {
    let text = format!(
        r#"Scene(
    name: "from_file",
    materials: {{ "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) }},
    bodies: [
        Body(name: "part", material: "steel", {source}, spacing: 0.5e-3, horizon_factor: 3.015,
            initial_velocity: [Rotation(center: (0.002, 0.0015, 0.001), angular_velocity: (0, 0, 2000))]),
    ],
    solver: Solver(end_time: 1.0, max_steps: Some(30)),
    output: Output(vtu: false),
)"#
    );
    let path = dir.join(format!("scene_{}.ron", source.len()));
    std::fs::write(&path, text).unwrap();
    path
}

fn built(path: &Path) -> Simulation {
    let registry = MaterialRegistry::with_builtin();
    let scene = load_scene(path, &[], &registry).unwrap_or_else(|e| panic!("{e}"));
    build(&path.display().to_string(), &scene, &registry, &RunOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

/// The bits of every position, velocity and mass, and the internal energy.
fn state(sim: &Simulation) -> (Vec<[u64; 7]>, u64) {
    let p = sim.points();
    let rows = (0..p.len())
        .map(|i| {
            let [x, y, z] = p.position[i].to_array().map(f64::to_bits);
            let [u, v, w] = p.velocity[i].to_array().map(f64::to_bits);
            [x, y, z, u, v, w, p.mass[i].to_bits()]
        })
        .collect();
    (rows, sim.energy().internal.to_bits())
}

fn assert_same_run(a: &mut Simulation, b: &mut Simulation) {
    assert_eq!(a.points().len(), b.points().len());
    assert_eq!(state(a), state(b), "the bodies differ before the run");
    a.run_steps(30);
    b.run_steps(30);
    assert!(a.energy().internal > 0.0, "the spinning body must strain");
    assert_eq!(state(a), state(b), "the runs differ");
}

/// A lattice filled inside a Gmsh mesh of the L-shape (tet4 and tet10, ASCII and binary) is
/// the lattice of the shape itself, particle for particle, and runs bitwise the same.
#[test]
fn a_lattice_inside_a_gmsh_mesh_is_the_shapes_lattice_and_runs_the_same() {
    let dir = folder("mesh");
    // 4 x 3 x 2 mm less 2 x 2 x 2 mm at 0.5 mm: 192 - 64 sites.
    assert_eq!(fill(&l_shape(), 0.5e-3).len(), 128);
    for (kind, binary) in [(TetKind::Tet4, false), (TetKind::Tet10, true)] {
        let file = format!("l_{kind:?}.msh");
        write_msh(&dir.join(&file), &mesh(&l_shape(), 1e-3, kind), kind, binary).unwrap();
        let mut from_mesh = built(&write_scene(&dir, &format!("mesh: Some(\"{file}\")")));
        let mut from_shape = built(&write_scene(&dir, &format!("shape: Some({})", ron_shape())));
        assert_eq!(from_shape.points().len(), 128);
        assert_same_run(&mut from_shape, &mut from_mesh);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn ron_shape() -> &'static str {
    "Difference(base: Box(min: (0, 0, 0), max: (0.004, 0.003, 0.002)), \
     subtract: [Box(min: (0.002, 0.001, -0.001), max: (0.005, 0.004, 0.003))])"
}

/// Inside a box turned off the axes (so its faces cut the lattice anywhere), the sites the tet
/// solid keeps are exactly those the box's own closed-form test keeps, and their count times
/// dx^3 approaches the box's volume as dx shrinks.
#[test]
fn a_tet_solid_keeps_exactly_the_sites_inside_a_turned_box() {
    let size = DVec3::new(0.004, 0.003, 0.002);
    let tets = mesh(&Shape::Box { min: -0.5 * size, max: 0.5 * size }, 0.5e-3, TetKind::Tet4);
    let turn = DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.5, 0.7);
    let centre = DVec3::new(0.01, -0.02, 0.003);
    let corners =
        tets.elements.iter().map(|e| [0, 1, 2, 3].map(|k| centre + turn * tets.nodes[e[k] as usize])).collect();
    let solid = TetSolid::new(corners);
    let volume = size.x * size.y * size.z;
    assert!((solid.volume() - volume).abs() < 1e-12 * volume, "tets {} against {volume}", solid.volume());
    let (lo, hi) = solid.bounds();
    let mut errors = Vec::new();
    for dx in [0.4e-3, 0.2e-3, 0.1e-3] {
        let every = fill_box(lo, hi, dx, |_| true);
        let kept = fill_box(lo, hi, dx, |p| solid.contains(p));
        let local = |p: DVec3| turn.transpose() * (p - centre);
        // Sites within 1e-9 m of a face may go either way; none of these lattices has one.
        let margin = |p: DVec3| (0.5 * size - local(p).abs()).min_element();
        assert!(every.iter().all(|p| margin(*p).abs() > 1e-9), "a site on a face at dx {dx}");
        let inside: Vec<DVec3> = every.iter().copied().filter(|p| margin(*p) > 0.0).collect();
        assert_eq!(kept, inside, "dx {dx}");
        errors.push((kept.len() as f64 * dx.powi(3) - volume).abs() / volume);
    }
    // A lattice's volume error is a surface effect: about proportional to dx.
    assert!(errors[2] < 0.05 && errors[2] < errors[0], "volume errors {errors:?}");
}

/// The same points written to a CSV file and to a VTU file, with their volumes, make the body
/// the shape makes: the same particles and masses, and bitwise the same run.
#[test]
fn a_point_file_body_is_the_shapes_body_in_csv_and_in_vtu() {
    let dir = folder("points");
    let sites = fill(&l_shape(), 0.5e-3);
    let volume = 0.5e-3f64.powi(3);
    // Extra columns, another column order and a comment line are allowed.
    let mut csv = String::from("# an L-shaped part\nid,volume,z,y,x\n");
    for (i, p) in sites.iter().enumerate() {
        csv.push_str(&format!("{i},{volume:e},{:e},{:e},{:e}\n", p.z, p.y, p.x));
    }
    std::fs::write(dir.join("part.csv"), csv).unwrap();
    let ascii = |values: &mut dyn Iterator<Item = f64>| values.map(|v| format!("{v:e}")).collect::<Vec<_>>().join(" ");
    let vtu = format!(
        r#"<?xml version="1.0"?>
<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian">
  <UnstructuredGrid>
    <Piece NumberOfPoints="{n}" NumberOfCells="0">
      <Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">{points}</DataArray></Points>
      <PointData><DataArray type="Float64" Name="volume" format="ascii">{volumes}</DataArray></PointData>
    </Piece>
  </UnstructuredGrid>
</VTKFile>
"#,
        n = sites.len(),
        points = ascii(&mut sites.iter().flat_map(|p| p.to_array())),
        volumes = ascii(&mut sites.iter().map(|_| volume)),
    );
    std::fs::write(dir.join("part.vtu"), vtu).unwrap();
    for file in ["part.csv", "part.vtu"] {
        let mut from_file = built(&write_scene(&dir, &format!("points: Some(\"{file}\")")));
        let mut from_shape = built(&write_scene(&dir, &format!("shape: Some({})", ron_shape())));
        assert_same_run(&mut from_shape, &mut from_file);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A point's volume comes from the file: a body of two volumes has each particle's mass
/// density x its own volume, and the body's mass their sum.
#[test]
fn point_volumes_from_the_file_set_each_particles_mass() {
    let dir = folder("volumes");
    let sites = fill(&Shape::Box { min: DVec3::ZERO, max: DVec3::splat(0.003) }, 0.5e-3);
    let volume_of = |p: DVec3| if p.x < 0.0015 { 0.5e-3f64.powi(3) } else { 0.6e-3f64.powi(3) };
    let mut csv = String::from("x,y,z,volume\n");
    for p in &sites {
        csv.push_str(&format!("{:e},{:e},{:e},{:e}\n", p.x, p.y, p.z, volume_of(*p)));
    }
    std::fs::write(dir.join("cloud.csv"), csv).unwrap();
    let sim = built(&write_scene(&dir, "points: Some(\"cloud.csv\")"));
    let points = sim.points();
    assert_eq!(points.len(), sites.len());
    for (i, p) in sites.iter().enumerate() {
        assert_eq!(points.reference[i].x, *p);
        assert_eq!(points.reference[i].volume, volume_of(*p));
        assert!((points.mass[i] - 7850.0 * volume_of(*p)).abs() <= 1e-15 * points.mass[i]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Bad point files and bodies that mix sources are errors naming the file, the line, the
/// column or the field.
#[test]
fn bad_point_files_and_mixed_sources_are_clear_errors() {
    let dir = folder("errors");
    let registry = MaterialRegistry::with_builtin();
    let error = |source: &str| {
        let path = write_scene(&dir, source);
        let file = path.display().to_string();
        match load_scene(&path, &[], &registry) {
            Err(e) => e.to_string(),
            Ok(scene) => build(&file, &scene, &registry, &RunOptions::default()).err().expect("must fail").to_string(),
        }
    };
    let files = [
        ("no_volume.csv", "x,y,z\n0,0,0\n", "no column 'volume'"),
        ("bad_number.csv", "x,y,z,volume\n0,0,0,1e-9\n0,abc,0,1e-9\n", "line 3, column 'y': 'abc'"),
        ("negative.csv", "x,y,z,volume\n0,0,0,-1e-9\n", "line 2, column 'volume'"),
        ("empty.csv", "x,y,z,volume\n", "holds no point"),
        (
            "no_volume.vtu",
            "<?xml version=\"1.0\"?><VTKFile type=\"UnstructuredGrid\"><UnstructuredGrid><Piece NumberOfPoints=\"1\" NumberOfCells=\"0\"><Points><DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">0 0 0</DataArray></Points></Piece></UnstructuredGrid></VTKFile>",
            "no point array 'volume'",
        ),
    ];
    for (name, text, expected) in files {
        std::fs::write(dir.join(name), text).unwrap();
        let e = error(&format!("points: Some(\"{name}\")"));
        assert!(e.contains(name) && e.contains(expected) && e.contains("field 'points'"), "{name}: {e}");
    }
    let e = error("points: Some(\"missing.csv\")");
    assert!(e.contains("missing.csv") && e.contains("cannot read"), "{e}");
    std::fs::write(dir.join("one.csv"), "x,y,z,volume\n0,0,0,1e-9\n").unwrap();
    let box_shape = "shape: Some(Box(min: (0, 0, 0), max: (0.002, 0.002, 0.002)))";
    let e = error(&format!("{box_shape}, points: Some(\"one.csv\")"));
    assert!(e.contains("field 'points'") && e.contains("remove its `shape`"), "{e}");
    let e = error(&format!("{box_shape}, mesh: Some(\"l.msh\")"));
    assert!(e.contains("field 'mesh'") && e.contains("either its `shape` or its Gmsh `mesh`"), "{e}");
    let e = error("points: Some(\"one.csv\"), lattice_jitter: 0.1");
    assert!(e.contains("field 'lattice_jitter'"), "{e}");
    let e = error("points: Some(\"one.csv\"), elements: Some(Tet4)");
    assert!(e.contains("field 'points'") && e.contains("FE body"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
