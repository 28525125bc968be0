//! The pictures: structure (ids, classes, counts), validity, and PNG output.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::{by_id, check_svg, count_class, model, planned, png_stats};
use pushgrasp_core::{Approach, Part, Point, Vector, Verdict, explain};
use pushgrasp_render::{
    ConvergencePicture, Curve, ExplanationPicture, PlanPicture, RenderError, convergence_svg,
    explanation_svg, plan_png, plan_svg, render_png,
};

#[test]
fn plan_picture_has_one_approach_line_per_candidate_and_both_gstar_jaws() {
    let (model, report) = planned("l_bracket", 20);
    let options = PlanPicture {
        title: "l_bracket".to_string(),
        perturbations: 30,
        ..PlanPicture::default()
    };
    let svg = plan_svg(&model, &report, &options);
    check_svg(&svg);
    let doc = roxmltree::Document::parse(&svg).expect("xml");

    assert_eq!(count_class(&doc, "approach"), model.candidates.len());
    // 30 asked for, but the run folded in only N = 20: those are drawn, and the
    // legend says so.
    assert_eq!(count_class(&doc, "perturbation"), 20);
    let legend = texts_under(&doc, "legend");
    assert!(
        legend.iter().any(|t| t == "20 of 20 perturbations"),
        "{legend:?}"
    );
    let fewer = plan_svg(
        &model,
        &report,
        &PlanPicture {
            perturbations: 8,
            ..options.clone()
        },
    );
    let fewer = roxmltree::Document::parse(&fewer).expect("xml");
    assert_eq!(count_class(&fewer, "perturbation"), 8);
    let legend = texts_under(&fewer, "legend");
    assert!(
        legend.iter().any(|t| t == "8 of 20 perturbations"),
        "{legend:?}"
    );
    // The jaw-2 contact dots of g* have their two legend entries: a filled
    // dot for a passing check, an open one for a failing check.
    let dots: Vec<_> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("legend-contact"))
        .collect();
    assert_eq!(dots.len(), 2);
    assert_ne!(dots[0].attribute("fill"), Some("#ffffff"));
    assert_eq!(dots[1].attribute("fill"), Some("#ffffff"));
    for entry in ["jaw-2 contact, check passes", "jaw-2 contact, fails"] {
        assert!(legend_has(&doc, entry), "no legend entry {entry:?}");
    }
    assert_eq!(
        count_class(&doc, "vertex-sigma"),
        model.nominal.vertices().len()
    );
    for id in [
        "part",
        "part-fill",
        "com",
        "com-sigma",
        "gstar",
        "gstar-approach",
        "gstar-jaw1",
        "gstar-jaw2",
        "gstar-label",
        "title",
        "subtitle",
        "legend",
    ] {
        assert!(by_id(&doc, id).is_some(), "no element with id {id}");
    }
    // The CoM circle has the model's sigma as radius.
    let r: f64 = by_id(&doc, "com-sigma")
        .and_then(|n| n.attribute("r"))
        .and_then(|r| r.parse().ok())
        .expect("com-sigma radius");
    assert!((r - model.uncertainty.sigma_com).abs() < 1e-2);
    // The label and title carry g*, Q* and the shape's name.
    let best = report.best.expect("g*");
    let label = by_id(&doc, "gstar-label")
        .and_then(|n| n.text())
        .expect("label text");
    assert!(label.contains(&format!("g* = {best}")), "{label}");
    assert!(label.contains(&format!("{:.1}%", report.q_star)), "{label}");
    let title = by_id(&doc, "title").and_then(|n| n.text()).expect("title");
    assert!(title.contains("l_bracket"));
    let subtitle = by_id(&doc, "subtitle")
        .and_then(|n| n.text())
        .expect("subtitle");
    assert!(subtitle.contains("N = 20"), "{subtitle}");
}

#[test]
fn approach_lines_are_proportional_to_q() {
    let (model, report) = planned("rectangle", 20);
    let svg = plan_svg(&model, &report, &PlanPicture::default());
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    let d_max = model.nominal.max_diameter();
    let mut seen = 0;
    for line in doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("approach"))
    {
        let f = |a: &str| -> f64 { line.attribute(a).and_then(|v| v.parse().ok()).expect(a) };
        let index: usize = line
            .attribute("data-index")
            .and_then(|v| v.parse().ok())
            .expect("data-index");
        let length = (f("x2") - f("x1")).hypot(f("y2") - f("y1"));
        let q = report.grasps[index].q;
        let expected = if q > 0.0 {
            (q / report.q_star * 0.25 * d_max).max(0.012 * d_max)
        } else {
            0.012 * d_max
        };
        assert!(
            (length - expected).abs() < 0.02,
            "grasp {index}: {length} vs {expected}"
        );
        // It starts at the contact point and points away from the part.
        let g = &model.candidates.grasps()[index];
        assert!((f("x1") - g.point.x).abs() < 0.01 && (f("y1") - g.point.y).abs() < 0.01);
        let back = Vector::new(f("x2") - f("x1"), f("y2") - f("y1"));
        assert!(back.dot(&g.direction) < 0.0);
        seen += 1;
    }
    assert_eq!(seen, model.candidates.len());
}

#[test]
fn every_builtin_part_gives_a_plan_picture_on_the_canvas() {
    for name in pushgrasp_shapes::builtin_names() {
        let (model, report) = planned(name, 8);
        let options = PlanPicture {
            title: name.to_string(),
            perturbations: 8,
            ..PlanPicture::default()
        };
        let svg = plan_svg(&model, &report, &options);
        check_svg(&svg);
        let doc = roxmltree::Document::parse(&svg).expect("xml");
        assert_eq!(
            count_class(&doc, "approach"),
            model.candidates.len(),
            "{name}"
        );
        assert!(by_id(&doc, "gstar-jaw1").is_some(), "{name}");
    }
}

#[test]
fn plan_png_renders_at_the_requested_size() {
    let (model, report) = planned("l_bracket", 20);
    let options = PlanPicture {
        width: 600.0,
        perturbations: 10,
        ..PlanPicture::default()
    };
    let svg = plan_svg(&model, &report, &options);
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    let height: f64 = doc
        .root_element()
        .attribute("height")
        .and_then(|h| h.parse().ok())
        .expect("height");
    let png = render_png(&svg, 1.0).expect("renders");
    let (w, h, ink) = png_stats(&png);
    assert_eq!((w, h), (600, height.ceil() as u32));
    assert!(ink > 1000, "only {ink} non-white pixels");
    let png2 = plan_png(&model, &report, &options, 2.0).expect("renders");
    let (w2, h2, _) = png_stats(&png2);
    assert_eq!((w2, h2), (1200, (2.0 * height).ceil() as u32));
}

#[test]
fn render_png_rejects_bad_input_with_typed_errors() {
    assert!(matches!(render_png("<svg", 1.0), Err(RenderError::Svg(_))));
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"/>"#;
    assert!(matches!(render_png(svg, 0.0), Err(RenderError::Scale(_))));
    assert!(matches!(
        render_png(svg, f64::NAN),
        Err(RenderError::Scale(_))
    ));
    assert!(matches!(
        render_png(svg, 1e6),
        Err(RenderError::Size { .. })
    ));
    let (w, h, ink) = png_stats(&render_png(svg, 3.0).expect("renders"));
    assert_eq!((w, h, ink), (30, 30, 0));
}

/// The ids an explanation picture must have, given how far the evaluation got.
fn check_explanation(part: &Part, e: &pushgrasp_core::Explanation) {
    let svg = explanation_svg(part, e, &ExplanationPicture::default());
    check_svg(&svg);
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    let has = |id: &str| by_id(&doc, id).is_some();
    assert!(has("part") && has("com") && has("jaw1-initial") && has("approach-line"));
    let verdict = by_id(&doc, "verdict")
        .and_then(|n| n.text())
        .expect("verdict");
    if e.outcome.verdict == Verdict::ForceClosure {
        assert_eq!(verdict, "SUCCEEDS: zero-slip push, then force closure");
    } else {
        // In words, not the internal snake_case name.
        assert_eq!(verdict, format!("FAILS: {}", e.outcome.verdict.describe()));
        assert!(!verdict.contains('_'), "{verdict}");
    }
    let reason = by_id(&doc, "reason")
        .and_then(|n| n.text())
        .expect("reason");
    assert_eq!(reason, e.reason);
    let contact = e.first_contact.is_ok();
    assert_eq!(has("friction-cone"), contact);
    assert_eq!(has("first-contact"), contact);
    let push = e.push.is_some();
    for id in [
        "jaw1-flush",
        "inverse-cone",
        "aligned-edge",
        "contact-section",
        "edge-line",
    ] {
        assert_eq!(has(id), push, "{id} for {:?}", e.outcome.verdict);
    }
    assert_eq!(has("jaw2"), e.closure.is_some());
    assert_eq!(
        count_class(&doc, "jaw2-contact"),
        e.closure.as_ref().map_or(0, |c| c.checks.len())
    );
    if let Some(p) = &e.push {
        assert!(count_class(&doc, "condition") >= p.conditions.len());
        assert_eq!(has("obstruction"), p.obstructed_by.is_some());
    }
}

#[test]
fn explanation_picture_works_for_every_verdict_reached_on_builtin_parts() {
    let mut verdicts = std::collections::BTreeSet::new();
    for name in [
        "l_bracket",
        "plug",
        "u_bracket",
        "long_strip",
        "hook_bracket",
    ] {
        let model = model(name, 1);
        let part = Part::new(model.nominal.vertices().to_vec(), model.center_of_mass);
        for g in model.candidates.grasps() {
            let approach = Approach {
                origin: g.point,
                direction: g.direction,
            };
            let e = explain(&part, &approach, &model.push);
            // One picture per (part, verdict) keeps the test quick.
            if verdicts.insert((name, e.outcome.verdict)) {
                check_explanation(&part, &e);
            }
        }
    }
    let reached: std::collections::BTreeSet<Verdict> = verdicts.iter().map(|(_, v)| *v).collect();
    assert!(reached.contains(&Verdict::ForceClosure));
    assert!(reached.len() >= 4, "only {reached:?}");
}

#[test]
fn explanation_of_a_miss_and_of_a_perturbed_shape() {
    let model = model("l_bracket", 1);
    let part = Part::new(model.nominal.vertices().to_vec(), model.center_of_mass);
    let miss = Approach {
        origin: Point::new(-1000.0, -1000.0),
        direction: Vector::new(1.0, 0.0),
    };
    let e = explain(&part, &miss, &model.push);
    assert_eq!(e.outcome.verdict, Verdict::Missed);
    check_explanation(&part, &e);

    let p = model.perturbation(3);
    let perturbed = Part::new(p.vertices, p.center_of_mass);
    let g = &model.candidates.grasps()[0];
    let e = explain(
        &perturbed,
        &Approach {
            origin: g.point,
            direction: g.direction,
        },
        &model.push,
    );
    check_explanation(&perturbed, &e);
}

#[test]
fn explanation_on_a_mismatched_part_leaves_out_what_does_not_fit() {
    let model = model("l_bracket", 1);
    let part = Part::new(model.nominal.vertices().to_vec(), model.center_of_mass);
    let best = model
        .candidates
        .grasps()
        .iter()
        .map(|g| {
            explain(
                &part,
                &Approach {
                    origin: g.point,
                    direction: g.direction,
                },
                &model.push,
            )
        })
        .find(|e| e.push.as_ref().is_some_and(|p| p.aligned_edge >= 3))
        .expect("a push aligning edge 3 or later");
    let triangle = Part::new(
        vec![
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(0.0, 10.0),
        ],
        Point::new(3.0, 3.0),
    );
    let svg = explanation_svg(&triangle, &best, &ExplanationPicture::default());
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    assert!(by_id(&doc, "aligned-edge").is_none());
    assert!(by_id(&doc, "verdict").is_some());
}

#[test]
fn explanation_text_is_escaped() {
    let model = model("rectangle", 1);
    let part = Part::new(model.nominal.vertices().to_vec(), model.center_of_mass);
    let g = &model.candidates.grasps()[0];
    let e = explain(
        &part,
        &Approach {
            origin: g.point,
            direction: g.direction,
        },
        &model.push,
    );
    let title = r#"<rect> & "quotes""#;
    let svg = explanation_svg(
        &part,
        &e,
        &ExplanationPicture {
            title: title.to_string(),
            ..ExplanationPicture::default()
        },
    );
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    assert_eq!(by_id(&doc, "title").and_then(|n| n.text()), Some(title));
    let png = render_png(&svg, 1.0).expect("renders");
    assert!(png_stats(&png).2 > 500);
}

#[test]
fn convergence_plot_has_one_curve_per_run_and_the_stable_markers() {
    let runs = [("l_bracket", 30), ("plug", 40), ("t_bracket", 25)];
    let curves: Vec<Curve> = runs
        .iter()
        .map(|(name, n)| Curve::from_convergence(*name, &planned(name, *n).1.convergence))
        .collect();
    let svg = convergence_svg(&curves, &ConvergencePicture::default());
    check_svg(&svg);
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    assert_eq!(count_class(&doc, "curve"), 3);
    assert_eq!(count_class(&doc, "band"), 3, "a 95% band per curve");
    for (curve, band) in curves.iter().zip(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("band")),
    ) {
        // Upper bound at every n, then the lower bound back.
        let points = band.attribute("points").expect("points");
        assert_eq!(points.split_whitespace().count(), 2 * curve.q_star.len());
    }
    assert!(by_id(&doc, "band-note").is_some());
    assert_eq!(count_class(&doc, "stable-marker"), 3);
    assert_eq!(count_class(&doc, "legend-entry"), 3);
    assert!(by_id(&doc, "x-axis").is_some() && by_id(&doc, "y-axis").is_some());
    assert!(count_class(&doc, "tick") >= 6);
    for (curve, node) in curves.iter().zip(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("curve")),
    ) {
        let points = node.attribute("points").expect("points");
        assert_eq!(points.split_whitespace().count(), curve.q_star.len());
        assert_eq!(node.attribute("data-label"), Some(curve.label.as_str()));
    }
    let markers: Vec<usize> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("stable-marker"))
        .filter_map(|n| n.attribute("data-n").and_then(|v| v.parse().ok()))
        .collect();
    let expected: Vec<usize> = curves.iter().filter_map(|c| c.stable_from).collect();
    assert_eq!(markers, expected);
    let png = render_png(&svg, 1.0).expect("renders");
    let (w, h, ink) = png_stats(&png);
    assert_eq!((w, h), (900, 520));
    assert!(ink > 1000);
}

#[test]
fn convergence_plot_tolerates_empty_and_odd_curves() {
    let options = ConvergencePicture::default();
    let svg = convergence_svg(&[], &options);
    check_svg(&svg);
    let curves = [
        Curve::new("one point", vec![100.0], Some(1)),
        Curve::new("gaps", vec![50.0, f64::NAN, 60.0, f64::INFINITY], None),
        Curve::new("empty", vec![], Some(3)),
        Curve::new("a very long label ".repeat(8), vec![10.0, 20.0], Some(2)),
    ];
    let svg = convergence_svg(&curves, &options);
    check_svg(&svg);
    let doc = roxmltree::Document::parse(&svg).expect("xml");
    assert_eq!(count_class(&doc, "curve"), 4);
    // Markers only where the stable point exists with a finite value.
    assert_eq!(count_class(&doc, "stable-marker"), 2);
    let fixed = convergence_svg(
        &curves[..1],
        &ConvergencePicture {
            y_range: Some((90.0, 100.0)),
            ..options
        },
    );
    check_svg(&fixed);
}

#[test]
#[should_panic(expected = "leaves the")]
fn the_canvas_check_catches_a_drawing_off_the_canvas() {
    check_svg(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"><rect x="5" y="5" width="20" height="2"/></svg>"#,
    );
}

/// Every length says its unit: the scale bar of both pictures and each length
/// in the explanation's text block.
#[test]
fn pictures_give_lengths_in_the_parts_unit() {
    let (model, report) = planned("l_bracket", 10);
    let plan = plan_svg(
        &model,
        &report,
        &PlanPicture {
            units: "mm".to_string(),
            ..PlanPicture::default()
        },
    );
    let part = Part::new(model.nominal.vertices().to_vec(), model.center_of_mass);
    let best = model.candidates.grasps()[report.best.expect("g*")];
    let approach = Approach {
        origin: best.point,
        direction: best.direction,
    };
    let e = explain(&part, &approach, &model.push);
    assert!(e.push.is_some() && e.closure.is_some(), "{:?}", e.outcome);
    let explanation = explanation_svg(
        &part,
        &e,
        &ExplanationPicture {
            units: "mm".to_string(),
            ..ExplanationPicture::default()
        },
    );
    for svg in [&plan, &explanation] {
        check_svg(svg);
        let doc = roxmltree::Document::parse(svg).expect("xml");
        let bar = by_id(&doc, "scale-bar").expect("a scale bar");
        let label: String = bar.descendants().filter_map(|n| n.text()).collect();
        assert!(label.trim().ends_with(" mm"), "{label}");
    }
    let doc = roxmltree::Document::parse(&explanation).expect("xml");
    let lines: Vec<&str> = doc
        .descendants()
        .filter(|n| matches!(n.attribute("class"), Some("detail" | "condition")))
        .filter_map(|n| n.text())
        .collect();
    let approach_line = lines.first().expect("a text block");
    assert!(approach_line.contains("jaw width"), "{approach_line}");
    assert!(approach_line.matches(" mm").count() >= 2, "{approach_line}");
    for step in ["1. first contact", "2. push", "3. jaw 2"] {
        let line = lines.iter().find(|l| l.starts_with(step)).expect(step);
        assert!(line.contains(" mm"), "{line}");
    }
    // Each length of the text block, of the Z condition lines and of the
    // drawing's tooltips carries the unit, not just the last of a group.
    let lengths = ["b1", "b2", "d", "g", "r", "S1", "g + r tan(phi)"];
    let checked: usize = lines
        .iter()
        .map(|l| assert_lengths_in(l, &lengths, "mm"))
        .sum();
    assert!(checked >= 10, "only {checked} lengths in {lines:?}");
    let z1 = lines
        .iter()
        .find(|l| l.starts_with("Z1"))
        .expect("a Z1 line");
    assert_eq!(assert_lengths_in(z1, &["r"], "mm"), 1, "{z1}");
    for id in ["inverse-cone", "contact-section"] {
        let title: String = by_id(&doc, id)
            .expect(id)
            .descendants()
            .filter(|n| n.has_tag_name("title"))
            .filter_map(|n| n.text())
            .collect();
        assert!(assert_lengths_in(&title, &lengths, "mm") >= 1, "{title}");
    }
    // The plan picture's centre-of-mass tooltip gives sigma in mm too.
    let plan = roxmltree::Document::parse(&plan).expect("xml");
    let sigma: String = by_id(&plan, "com-sigma")
        .expect("com-sigma")
        .descendants()
        .filter(|n| n.has_tag_name("title"))
        .filter_map(|n| n.text())
        .collect();
    assert_eq!(assert_lengths_in(&sigma, &["sigma"], "mm"), 1, "{sigma}");
}

/// The texts of every `<text>` element under the element with `id`.
fn texts_under(doc: &roxmltree::Document, id: &str) -> Vec<String> {
    by_id(doc, id)
        .map(|g| {
            g.descendants()
                .filter(|n| n.has_tag_name("text"))
                .map(|n| {
                    n.descendants()
                        .filter(|t| t.is_text())
                        .filter_map(|t| t.text())
                        .collect()
                })
                .collect()
        })
        .unwrap_or_default()
}

fn legend_has(doc: &roxmltree::Document, entry: &str) -> bool {
    texts_under(doc, "legend").iter().any(|t| t == entry)
}

/// Every `NAME = x` in `text` is followed by ` unit`, and every interval
/// `NAME = [a, b]` by `] unit`; returns how many were checked.
fn assert_lengths_in(text: &str, names: &[&str], unit: &str) -> usize {
    let mut checked = 0;
    for name in names {
        let key = format!("{name} = ");
        for (at, _) in text.match_indices(&key) {
            // Skip a longer name ending in this one (`b1` inside `sb1`).
            if text[..at]
                .chars()
                .next_back()
                .is_some_and(|c| c.is_alphanumeric() || c == '_')
            {
                continue;
            }
            let rest = &text[at + key.len()..];
            // `b2 = g + mu r = 12.5 mm` names a formula, not a number.
            if !rest.starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '[')) {
                continue;
            }
            let tail = if rest.starts_with('[') {
                let close = rest.find(']').expect("a closed interval");
                &rest[close + 1..]
            } else {
                let end = rest
                    .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+')))
                    .unwrap_or(rest.len());
                &rest[end..]
            };
            assert!(
                tail.starts_with(&format!(" {unit}")),
                "{name} without its unit in {text:?}"
            );
            checked += 1;
        }
    }
    checked
}
