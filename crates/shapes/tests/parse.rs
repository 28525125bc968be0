//! Parsing and structural checks of the shape file format.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use pushgrasp_shapes::{DEFAULT_NAME, ShapeError, ShapeFile};

const TRI: &str = r#"{"vertices": [[0, 0], [40, 0], [0, 30]]}"#;

#[test]
fn defaults_applied() {
    let s = ShapeFile::from_json_str(TRI).expect("parses");
    assert_eq!(s.name, DEFAULT_NAME);
    assert_eq!(s.description, "");
    assert_eq!(s.units, "px");
    assert_eq!(s.vertices, vec![[0.0, 0.0], [40.0, 0.0], [0.0, 30.0]]);
    assert_eq!(s.center_of_mass, None);
    let named = ShapeFile::from_json_str_with_name(TRI, "wedge").expect("parses");
    assert_eq!(named.name, "wedge");
    let explicit = r#"{"name": "given", "vertices": [[0, 0], [40, 0], [0, 30]]}"#;
    let s = ShapeFile::from_json_str_with_name(explicit, "wedge").expect("parses");
    assert_eq!(s.name, "given");
}

#[test]
fn round_trip_all_fields() {
    let s = ShapeFile {
        name: "odd \"name\"\twith escapes".into(),
        description: "ünïcode and \\ backslash".into(),
        units: "mm".into(),
        vertices: vec![[0.1, -2.5], [1e-7, 3.0], [123456.789, 0.30000000000000004]],
        center_of_mass: Some([1.0 / 3.0, -0.0]),
    };
    let text = s.to_json_pretty();
    assert_eq!(ShapeFile::from_json_str(&text).expect("reparse"), s);
    // serde's own path agrees with the pretty printer.
    let compact = serde_json::to_string(&s).expect("serializes");
    assert_eq!(ShapeFile::from_json_str(&compact).expect("reparse"), s);
    let via_serde: ShapeFile = serde_json::from_str(&text).expect("serde path");
    assert_eq!(via_serde, s);
}

#[test]
fn optional_fields_omitted_when_empty() {
    let s = ShapeFile::from_json_str(TRI).expect("parses");
    let text = s.to_json_pretty();
    assert!(!text.contains("description"));
    assert!(!text.contains("center_of_mass"));
    assert_eq!(ShapeFile::from_json_str(&text).expect("reparse"), s);
}

#[test]
fn closing_duplicate_dropped() {
    let closed = r#"{"vertices": [[0, 0], [40, 0], [0, 30], [0, 0]]}"#;
    let s = ShapeFile::from_json_str(closed).expect("parses");
    assert_eq!(s.vertices.len(), 3);
    // Only an exact repeat of the first vertex is dropped.
    let open = r#"{"vertices": [[0, 0], [40, 0], [0, 30], [0, 0.5]]}"#;
    assert_eq!(
        ShapeFile::from_json_str(open)
            .expect("parses")
            .vertices
            .len(),
        4
    );
}

#[test]
fn unknown_field_rejected_by_name() {
    let typo = r#"{"vertices": [[0, 0], [40, 0], [0, 30]], "centre_of_mass": [1, 1]}"#;
    let err = ShapeFile::from_json_str(typo).expect_err("unknown field");
    assert!(matches!(err, ShapeError::Json(_)));
    let msg = err.to_string();
    assert!(msg.contains("centre_of_mass"), "{msg}");
    assert!(msg.contains("line"), "position is reported: {msg}");
    // The serde path rejects it too.
    assert!(serde_json::from_str::<ShapeFile>(typo).is_err());
}

#[test]
fn missing_vertices_rejected() {
    let err = ShapeFile::from_json_str(r#"{"name": "x"}"#).expect_err("no vertices");
    assert!(err.to_string().contains("vertices"), "{err}");
}

#[test]
fn too_few_vertices_rejected() {
    for (json, count) in [
        (r#"{"vertices": []}"#, 0),
        (r#"{"vertices": [[0, 0], [1, 1]]}"#, 2),
        // Closing duplicate dropped first, leaving two.
        (r#"{"vertices": [[0, 0], [1, 1], [0, 0]]}"#, 2),
    ] {
        match ShapeFile::from_json_str(json) {
            Err(ShapeError::TooFewVertices { count: c }) => assert_eq!(c, count, "{json}"),
            other => panic!("{json}: {other:?}"),
        }
    }
    assert!(serde_json::from_str::<ShapeFile>(r#"{"vertices": [[0, 0]]}"#).is_err());
}

#[test]
fn malformed_vertices_rejected() {
    for json in [
        r#"{"vertices": [[0, 0, 1], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [[0], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [["0", 0], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [[0, 0], [1, 0], [0, 1]], "center_of_mass": [1]}"#,
        r#"{"vertices": [[0, 0], [1, 0], [0, 1]], "name": 3}"#,
        r#"[[0, 0], [1, 0], [0, 1]]"#,
        "",
    ] {
        let err = ShapeFile::from_json_str(json).expect_err(json);
        assert!(matches!(err, ShapeError::Json(_)), "{json}: {err:?}");
    }
}

#[test]
fn non_finite_numbers() {
    // JSON has no NaN or Infinity literals, and overflowing numbers are refused.
    for json in [
        r#"{"vertices": [[NaN, 0], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [[Infinity, 0], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [[1e400, 0], [1, 0], [0, 1]]}"#,
        r#"{"vertices": [[0, 0], [1, 0], [0, 1]], "center_of_mass": [-1e999, 0]}"#,
    ] {
        assert!(
            matches!(ShapeFile::from_json_str(json), Err(ShapeError::Json(_))),
            "{json}"
        );
    }
    // Shapes built in code are checked by validate().
    let mut s = ShapeFile::from_json_str(TRI).expect("parses");
    s.vertices[2][1] = f64::INFINITY;
    assert!(matches!(
        s.validate(),
        Err(ShapeError::NonFiniteVertex { index: 2, .. })
    ));
    s.vertices[2][1] = 30.0;
    s.center_of_mass = Some([f64::NAN, 1.0]);
    assert!(matches!(
        s.validate(),
        Err(ShapeError::NonFiniteCenterOfMass { .. })
    ));
    // A non-finite value is written as null, which does not parse back.
    assert!(s.to_json_pretty().contains("null"));
    assert!(ShapeFile::from_json_str(&s.to_json_pretty()).is_err());
}

#[test]
fn load_uses_file_stem() {
    let dir = std::env::temp_dir().join(format!("pushgrasp-shapes-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("my_part.json");
    std::fs::write(&path, TRI).expect("write");
    let s = ShapeFile::load(&path).expect("loads");
    assert_eq!(s.name, "my_part");
    let missing = dir.join("absent.json");
    match ShapeFile::load(&missing) {
        Err(e @ ShapeError::Io { .. }) => assert!(e.to_string().contains("absent.json")),
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
