//! Outlines from SVG and DXF drawings, against the same part's shape file.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::path::PathBuf;

use pushgrasp_outline::{OutlineError, OutlineOptions, read_dxf, read_outline, read_svg};

fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name)
}

fn pick(id: &str) -> OutlineOptions {
    OutlineOptions {
        id: Some(id.into()),
        ..OutlineOptions::default()
    }
}

const BRACKET: [[f64; 2]; 6] = [
    [0.0, 0.0],
    [80.0, 0.0],
    [80.0, 20.0],
    [20.0, 20.0],
    [20.0, 50.0],
    [0.0, 50.0],
];

#[test]
fn the_example_svg_and_dxf_are_the_shape_file_exactly() {
    let svg = read_outline(&example("bracket.svg"), &OutlineOptions::default()).unwrap();
    assert_eq!(svg.vertices, BRACKET);
    assert_eq!(svg.source, "path `bracket`");
    let dxf = read_outline(&example("bracket.dxf"), &OutlineOptions::default()).unwrap();
    assert_eq!(dxf.vertices, BRACKET);
    assert!(dxf.assumed.is_none(), "the example says $INSUNITS 4 (mm)");
    assert!(dxf.source.contains("layer `PART`"), "{}", dxf.source);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(example("bracket.json")).unwrap()).unwrap();
    let from_json: Vec<[f64; 2]> = serde_json::from_value(json["vertices"].clone()).unwrap();
    assert_eq!(from_json, BRACKET);
}

#[test]
fn svg_units_come_from_the_document_size_and_view_box() {
    // 2 in wide drawn in a 0..100 view box: one user unit is 0.508 mm.
    let svg =
        br#"<svg xmlns="http://www.w3.org/2000/svg" width="2in" height="1in" viewBox="0 0 100 50">
        <rect x="0" y="0" width="100" height="50" fill="black"/></svg>"#;
    let o = read_svg(svg, &OutlineOptions::default()).unwrap();
    let xs: Vec<f64> = o.vertices.iter().map(|v| v[0]).collect();
    let max = xs.iter().copied().fold(f64::MIN, f64::max);
    assert_eq!(max, 50.8);
    // A transform on a group is applied too.
    let svg = br#"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">
        <g transform="translate(10 0) scale(2)"><rect id="r" x="0" y="0" width="10" height="5"/></g></svg>"#;
    let o = read_svg(svg, &pick("r")).unwrap();
    assert!(o.vertices.contains(&[30.0, 90.0]), "{:?}", o.vertices);
    assert!(o.vertices.contains(&[10.0, 100.0]), "{:?}", o.vertices);
}

#[test]
fn svg_curves_are_flattened_within_the_tolerance() {
    let svg =
        br#"<svg xmlns="http://www.w3.org/2000/svg" width="60mm" height="60mm" viewBox="0 0 60 60">
        <path id="disc" d="M 10 30 A 20 20 0 0 1 50 30 A 20 20 0 0 1 10 30 Z"/></svg>"#;
    for tolerance in [0.1, 0.01] {
        let o = read_svg(
            svg,
            &OutlineOptions {
                id: None,
                tolerance_mm: tolerance,
            },
        )
        .unwrap();
        for [x, y] in &o.vertices {
            let r = (x - 30.0).hypot(y - 30.0);
            assert!(
                (r - 20.0).abs() <= tolerance + 0.002,
                "vertex at radius {r}"
            );
        }
        // Chords' midpoints are within the tolerance too.
        let n = o.vertices.len();
        for i in 0..n {
            let [a, b] = [o.vertices[i], o.vertices[(i + 1) % n]];
            let r = ((a[0] + b[0]) / 2.0 - 30.0).hypot((a[1] + b[1]) / 2.0 - 30.0);
            assert!(
                20.0 - r <= tolerance + 0.002,
                "chord midpoint at radius {r}"
            );
        }
        assert!(n > 10);
    }
}

#[test]
fn holes_and_missing_names_are_clear_errors() {
    let holed = br#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="50mm" viewBox="0 0 50 50">
        <path id="plate" fill-rule="evenodd" d="M 0 0 H 50 V 50 H 0 Z M 20 20 H 30 V 30 H 20 Z"/></svg>"#;
    let e = read_svg(holed, &OutlineOptions::default()).unwrap_err();
    assert!(
        matches!(e, OutlineError::SeveralLoops { loops: 2, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("path `plate`"), "{e}");
    let e = read_svg(holed, &pick("nope")).unwrap_err();
    assert!(
        e.to_string().contains("nope") && e.to_string().contains("plate"),
        "{e}"
    );
    let open = br#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="50mm"><path d="M 0 0 L 10 10" stroke="black"/></svg>"#;
    assert!(matches!(
        read_svg(open, &OutlineOptions::default()),
        Err(OutlineError::NoClosedLoop(_))
    ));
    assert!(matches!(
        read_svg(b"not svg", &OutlineOptions::default()),
        Err(OutlineError::Svg(_))
    ));
}

/// A minimal ASCII DXF with the given header units and entities.
fn dxf(units: Option<i32>, entities: &[String]) -> Vec<u8> {
    let mut lines = vec![
        "0", "SECTION", "2", "HEADER", "9", "$ACADVER", "1", "AC1015",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    if let Some(u) = units {
        lines.extend(["9".into(), "$INSUNITS".into(), "70".into(), u.to_string()]);
    }
    lines.extend(["0", "ENDSEC", "0", "SECTION", "2", "ENTITIES"].map(String::from));
    lines.extend(entities.iter().cloned());
    lines.extend(["0", "ENDSEC", "0", "EOF"].map(String::from));
    (lines.join("\n") + "\n").into_bytes()
}

/// An LWPOLYLINE: `(x, y, bulge)` vertices.
fn lwpolyline(handle: &str, layer: &str, closed: bool, vertices: &[(f64, f64, f64)]) -> String {
    let mut l = vec![
        "0".to_string(),
        "LWPOLYLINE".into(),
        "5".into(),
        handle.into(),
        "8".into(),
        layer.into(),
        "100".into(),
        "AcDbEntity".into(),
        "100".into(),
        "AcDbPolyline".into(),
        "90".into(),
        vertices.len().to_string(),
        "70".into(),
        if closed { "1" } else { "0" }.into(),
    ];
    for (x, y, b) in vertices {
        l.extend(["10".into(), x.to_string(), "20".into(), y.to_string()]);
        if *b != 0.0 {
            l.extend(["42".into(), b.to_string()]);
        }
    }
    l.join("\n")
}

#[test]
fn dxf_units_bulges_and_choices() {
    let square = [
        (0.0, 0.0, 0.0),
        (2.0, 0.0, 0.0),
        (2.0, 1.0, 0.0),
        (0.0, 1.0, 0.0),
    ];
    // Inches.
    let o = read_dxf(
        &dxf(Some(1), &[lwpolyline("A1", "P", true, &square)]),
        &OutlineOptions::default(),
    )
    .unwrap();
    assert_eq!(o.vertices[1], [50.8, 0.0]);
    // No units: millimetres, said so.
    let o = read_dxf(
        &dxf(None, &[lwpolyline("A1", "P", true, &square)]),
        &OutlineOptions::default(),
    )
    .unwrap();
    assert_eq!(o.vertices[2], [2.0, 1.0]);
    assert!(o.assumed.is_some());
    // A slot: two half circles by bulges (radius 5 mm).
    let slot = [
        (0.0, 0.0, 0.0),
        (20.0, 0.0, 1.0),
        (20.0, 10.0, 0.0),
        (0.0, 10.0, 1.0),
    ];
    let o = read_dxf(
        &dxf(Some(4), &[lwpolyline("B", "P", true, &slot)]),
        &OutlineOptions::default(),
    )
    .unwrap();
    assert!(o.vertices.len() > 20);
    for &[x, y] in &o.vertices {
        if x > 20.0 {
            assert!(
                ((x - 20.0).hypot(y - 5.0) - 5.0).abs() < 0.002,
                "({x}, {y})"
            );
        }
        if x < 0.0 {
            assert!((x.hypot(y - 5.0) - 5.0).abs() < 0.002, "({x}, {y})");
        }
    }
    assert!(
        o.vertices.iter().any(|v| v[0] > 24.9),
        "the bulge bows outward"
    );
    // Two closed loops: ambiguous unless one is picked by layer or handle.
    let two = dxf(
        Some(4),
        &[
            lwpolyline("C1", "OUTER", true, &square),
            lwpolyline("C2", "HOLE", true, &square),
        ],
    );
    let e = read_dxf(&two, &OutlineOptions::default()).unwrap_err();
    assert!(matches!(e, OutlineError::Ambiguous { count: 2, .. }), "{e}");
    assert!(
        e.to_string().contains("OUTER") && e.to_string().contains("C2"),
        "{e}"
    );
    assert_eq!(
        read_dxf(&two, &pick("OUTER")).unwrap().source,
        "LWPOLYLINE handle C1 on layer `OUTER`"
    );
    assert_eq!(
        read_dxf(&two, &pick("c2")).unwrap().source,
        "LWPOLYLINE handle C2 on layer `HOLE`"
    );
    // Open polylines are not outlines.
    let e = read_dxf(
        &dxf(Some(4), &[lwpolyline("D", "P", false, &square)]),
        &OutlineOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("1 open"), "{e}");
}

/// One DXF entity from its group codes (`code`, `value` pairs after the type).
fn entity(kind: &str, handle: &str, layer: &str, codes: &[(i32, f64)]) -> String {
    let mut l = vec![
        "0".to_string(),
        kind.into(),
        "5".into(),
        handle.into(),
        "8".into(),
        layer.into(),
    ];
    for (code, value) in codes {
        l.extend([code.to_string(), value.to_string()]);
    }
    l.join("\n")
}

fn line(handle: &str, from: (f64, f64), to: (f64, f64)) -> String {
    entity(
        "LINE",
        handle,
        "P",
        &[(10, from.0), (20, from.1), (11, to.0), (21, to.1)],
    )
}

/// An ARC: centre, radius, start and end angle (degrees, counter-clockwise).
fn arc(handle: &str, centre: (f64, f64), radius: f64, angles: (f64, f64)) -> String {
    entity(
        "ARC",
        handle,
        "P",
        &[
            (10, centre.0),
            (20, centre.1),
            (40, radius),
            (50, angles.0),
            (51, angles.1),
        ],
    )
}

#[test]
fn dxf_line_and_arc_loops_and_circles() {
    // The slot of `dxf_units_bulges_and_choices` as CAD programs export a
    // sketch: lines and arcs, out of order, one line drawn backwards.
    let slot = [
        (0.0, 0.0, 0.0),
        (20.0, 0.0, 1.0),
        (20.0, 10.0, 0.0),
        (0.0, 10.0, 1.0),
    ];
    let polyline = read_dxf(
        &dxf(Some(4), &[lwpolyline("B", "P", true, &slot)]),
        &OutlineOptions::default(),
    )
    .unwrap();
    let pieces = dxf(
        Some(4),
        &[
            arc("E2", (20.0, 5.0), 5.0, (270.0, 90.0)),
            line("E1", (0.0, 0.0), (20.0, 0.0)),
            arc("E4", (0.0, 5.0), 5.0, (90.0, 270.0)),
            line("E3", (0.0, 10.0), (20.0, 10.0)),
        ],
    );
    let chained = read_dxf(&pieces, &OutlineOptions::default()).unwrap();
    assert_eq!(
        chained.source,
        "chain of 4 LINE/ARC pieces from handle E2 on layer `P`"
    );
    // The same loop from another starting vertex and in the same sense.
    let mut expected = polyline.vertices.clone();
    let start = expected
        .iter()
        .position(|v| *v == chained.vertices[0])
        .expect("the chain starts on a vertex of the polyline");
    expected.rotate_left(start);
    assert_eq!(chained.vertices, expected);

    // A circle is a loop of its own: with the slot, two loops to choose from.
    let with_hole = dxf(
        Some(4),
        &[
            lwpolyline("B", "OUTER", true, &slot),
            entity("CIRCLE", "CC", "HOLE", &[(10, 10.0), (20, 5.0), (40, 2.0)]),
        ],
    );
    let e = read_dxf(&with_hole, &OutlineOptions::default()).unwrap_err();
    assert!(matches!(e, OutlineError::Ambiguous { count: 2, .. }), "{e}");
    let circle = read_dxf(&with_hole, &pick("HOLE")).unwrap();
    assert!(circle.vertices.len() > 20);
    for &[x, y] in &circle.vertices {
        assert!(
            ((x - 10.0).hypot(y - 5.0) - 2.0).abs() < 0.002,
            "({x}, {y})"
        );
    }
    // An arc whose normal points down (-z) is mirrored in x, as DXF's
    // object coordinates say: centre (-5, 0) in the drawing.
    let mirrored = dxf(
        Some(4),
        &[
            entity(
                "ARC",
                "A1",
                "P",
                &[
                    (10, 5.0),
                    (20, 0.0),
                    (40, 5.0),
                    (50, 0.0),
                    (51, 180.0),
                    (230, -1.0),
                ],
            ),
            line("A2", (-10.0, 0.0), (0.0, 0.0)),
        ],
    );
    let half_disc = read_dxf(&mirrored, &OutlineOptions::default()).unwrap();
    assert!(
        half_disc
            .vertices
            .iter()
            .all(|&[x, y]| x <= 1e-9 && y >= -1e-9)
    );
    assert!(
        half_disc
            .vertices
            .iter()
            .any(|&[x, y]| (x + 5.0).abs() < 0.5 && y > 4.9)
    );
    // A chain that does not close is open, and said so.
    let open = dxf(
        Some(4),
        &[
            line("B1", (0.0, 0.0), (1.0, 0.0)),
            line("B2", (1.0, 0.0), (1.0, 1.0)),
        ],
    );
    let e = read_dxf(&open, &OutlineOptions::default()).unwrap_err();
    assert!(e.to_string().contains("1 open"), "{e}");
}
