//! The command line as a user meets it: real processes, real files.

use std::process::Command;

fn metagrain(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_metagrain"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn mesh_json_has_the_documented_keys() {
    let (code, out, err) = metagrain(&["mesh", "--lobes", "42", "--amplitude", "0.30", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in [
        "nodes",
        "triangles",
        "min_angle_deg",
        "void_area_rel_error",
        "outer_boundary_nodes",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert!(v["min_angle_deg"].as_f64().unwrap() >= 20.0);
    assert!(v["void_area_rel_error"].as_f64().unwrap().abs() < 1e-3);
}

#[test]
fn mesh_and_cell_write_their_files() {
    let dir = std::env::temp_dir().join(format!("metagrain-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("peanut mesh.svg");
    let vtu = dir.join("peanut.vtu");
    let (code, out, err) = metagrain(&[
        "mesh",
        "--lobes",
        "2",
        "--amplitude",
        "0.16",
        "--theta",
        "30",
        "--svg",
        svg.to_str().unwrap(),
        "--vtu",
        vtu.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("min angle") && out.contains("void area"), "{out}");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    assert!(std::fs::read_to_string(&vtu).unwrap().contains("UnstructuredGrid"));
    let cell = dir.join("cell.svg");
    let (code, out, err) = metagrain(&[
        "cell",
        "--grains",
        "5",
        "--lobes",
        "4",
        "--amplitude",
        "0.16",
        "--seed",
        "3",
        "--svg",
        cell.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("5 grains (2 columns x 3 rows)"), "{out}");
    let drawing = std::fs::read_to_string(&cell).unwrap();
    // 5 grains (one path each) and 2 x 3 platen disks.
    assert_eq!(drawing.matches("<path").count(), 5);
    assert_eq!(drawing.matches("<circle").count(), 6);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_refused_with_the_field_the_value_and_what_is_accepted() {
    let (code, _, err) = metagrain(&["mesh", "--lobes", "2", "--amplitude", "0.6"]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid amplitude A = 0.6: A < 0.489898"), "{err}");
    let (code, _, err) = metagrain(&[
        "cell",
        "--columns",
        "2",
        "--rows",
        "2",
        "--theta",
        "0",
        "--svg",
        "/nonexistent/x.svg",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid rows = 2: an odd integer"), "{err}");
    let (code, _, err) = metagrain(&["mesh", "--size", "-1"]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid mesh size = -1 mm"), "{err}");
    // Nothing is written when the input is bad.
    assert!(!std::path::Path::new("/nonexistent/x.svg").exists());
}

#[test]
fn help_explains_units() {
    let (code, out, _) = metagrain(&["mesh", "--help"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("in units of R") && out.contains("in mm") && out.contains("degrees"),
        "{out}"
    );
}

#[test]
fn simulate_writes_the_documented_json_and_csv() {
    let dir = std::env::temp_dir().join(format!("metagrain-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("out.json");
    let csv = dir.join("out.csv");
    // A peanut at 200 degrees: the same grain as at 20 (its period is 180).
    let (code, out, err) = metagrain(&[
        "simulate",
        "--grains",
        "1",
        "--lobes",
        "2",
        "--amplitude",
        "0.16",
        "--theta",
        "200",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("MPa"), "{out}");
    // stderr is a pipe here, not a terminal: progress comes as lines, one
    // as each stage starts and one at the end of the shear.
    let lines: Vec<&str> = err.lines().collect();
    assert!(lines.first().is_some_and(|l| l.starts_with("compression ")), "{err}");
    assert!(lines.iter().any(|l| l.starts_with("shear ")), "{err}");
    assert!(
        lines
            .last()
            .is_some_and(|l| l.starts_with("shear       100.0 % (gamma 3.000 %)") && l.contains("Newton iterations")),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "G_pa",
        "fit_r2",
        "anisotropy",
        "compression_strain",
        "max_strain",
        "steps",
        "newton_iterations",
        "wall_s",
        "valid",
        "flags",
        "params",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert!(v["G_pa"].as_f64().unwrap() > 0.0);
    assert!(out.contains("theta = 20 deg (200 reduced modulo 360/2 deg)"), "{out}");
    assert_eq!(
        v["params"]["orientation"]["uniform"]["theta_deg"].as_f64(),
        Some(20.0),
        "{}",
        v["params"]
    );
    assert_eq!(v["theta_as_given_deg"].as_f64(), Some(200.0));
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(rows.starts_with("stage,t,gamma,fx_n_per_m"));
    assert_eq!(rows.lines().count() - 1, v["steps"].as_u64().unwrap() as usize);
    std::fs::remove_dir_all(&dir).unwrap();
    let (code, _, err) = metagrain(&["simulate", "--grains", "1", "--friction", "-1"]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid friction mu = -1"), "{err}");
}

#[test]
fn simulate_writes_vtu_snapshots_for_paraview() {
    let dir = std::env::temp_dir().join(format!("metagrain-vtu-{}", std::process::id()));
    let (code, _, err) = metagrain(&[
        "simulate",
        "--grains",
        "1",
        "--vtu-dir",
        dir.to_str().unwrap(),
        "--every",
        "100",
    ]);
    assert_eq!(code, 0, "{err}");
    let pvd = std::fs::read_to_string(dir.join("cell.pvd")).unwrap();
    let files: Vec<&str> = pvd.lines().filter(|l| l.contains("<DataSet")).collect();
    assert!(files.len() >= 3, "{pvd}");
    // The last snapshot: every node of the grain, displacement and stress arrays.
    let last = files
        .last()
        .unwrap()
        .split("file=\"")
        .nth(1)
        .unwrap()
        .trim_end_matches("\"/>");
    let vtu = std::fs::read_to_string(dir.join(last)).unwrap();
    let piece = vtu.lines().find(|l| l.contains("<Piece")).unwrap();
    assert!(
        piece.contains("NumberOfPoints=\"")
            && vtu.contains("Name=\"displacement\"")
            && vtu.contains("Name=\"sigma_xy\"")
    );
    let contacts = std::fs::read_to_string(dir.join(last.replace("cell_", "contacts_"))).unwrap();
    assert!(contacts.contains("Name=\"force\""));
    assert!(
        !contacts.contains("NumberOfPoints=\"0\""),
        "no contacts at the end of shear"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn simulate_draws_the_deformed_cell_with_its_force_network() {
    let dir = std::env::temp_dir().join(format!("metagrain-net-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("net.svg");
    let (code, _, err) = metagrain(&[
        "simulate",
        "--columns",
        "2",
        "--rows",
        "3",
        "--size",
        "1",
        "--gamma-max",
        "0.01",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<?xml") || text.starts_with("<svg"), "{}", &text[..60]);
    // Five deformed grains (outer ring and void, one path each), six platen
    // disks, and force lines whose widths differ with the force.
    assert_eq!(text.matches("<path").count(), 5);
    assert_eq!(text.matches("<circle").count(), 6);
    let widths: Vec<f64> = text
        .split("stroke=\"#c0392b\" stroke-width=\"")
        .skip(1)
        .map(|s| s[..s.find('"').unwrap()].parse().unwrap())
        .collect();
    assert!(widths.len() >= 10, "{} force lines", widths.len());
    let (lo, hi) = widths
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &w| (l.min(w), h.max(w)));
    assert!(hi > 2.0 * lo && (hi - 1.0).abs() < 1e-9, "widths {lo} to {hi} mm");
    assert!(text.contains("largest") && text.contains("N/m"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn study_accuracy_refuses_a_bad_design_before_any_run() {
    let (code, _, err) = metagrain(&["study", "accuracy", "--designs", "2-0.16"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid --designs = 2-0.16") && err.contains("N_LOBE:A"),
        "{err}"
    );
    let (code, _, err) = metagrain(&["study", "accuracy", "--grains", "7"]);
    assert_eq!(code, 2);
    assert!(err.contains("grains"), "{err}");
}

/// A reader that goes away (`metagrain plan ... | head -1`) ends the command
/// as it ends any Unix filter, by SIGPIPE, without a panic's message. The
/// pipe's read end is closed before the process starts, so every write fails.
#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_the_output_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let spec = concat!(env!("CARGO_MANIFEST_DIR"), "/campaigns/paper-uniform.json");
    let db = std::env::temp_dir().join(format!("metagrain-pipe-{}.sqlite", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_metagrain"))
        .args(["plan", spec, "--dry-run", "--db"])
        .arg(&db)
        .stdout(writer)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}: {err}", out.status);
    assert!(!db.exists(), "a dry run writes no store");
}
