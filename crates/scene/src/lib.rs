//! # pushgrasp-scene
//!
//! The Foxglove view of a plan, without any rasteriser: a
//! `foxglove.SceneUpdate` message (JSON encoding, [`foxglove_scene_update_json`])
//! with its vendored JSON Schema, the length units of a part
//! ([`metres_per_unit`]), and the colours ([`color`]) and geometry helpers
//! ([`geometry`]) that the pictures in `pushgrasp-render` share with it.
//!
//! ```
//! use pushgrasp_core::{ObjectModel, PlanParams, Point, plan};
//! use pushgrasp_scene::{foxglove_scene_update_json, metres_per_unit};
//!
//! let rect = [Point::new(0.0, 0.0), Point::new(300.0, 0.0), Point::new(300.0, 120.0), Point::new(0.0, 120.0)];
//! let params = PlanParams { perturbations: 10, ..PlanParams::default() };
//! let model = ObjectModel::build(&rect, None, params).unwrap();
//! let report = plan(&model);
//! let metres = metres_per_unit("mm").unwrap();
//! let json = foxglove_scene_update_json(&model, Some(&report), &[], 0, metres);
//! let scene: serde_json::Value = serde_json::from_slice(&json).unwrap();
//! // 300 mm wide: 0.3 m in the scene.
//! assert_eq!(scene["entities"][0]["lines"][0]["points"][1]["x"], 0.3);
//! ```

pub mod color;
mod foxglove;
pub mod geometry;
mod units;

pub use color::{Rgb, q_color};
pub use foxglove::{
    FOXGLOVE_FRAME, FOXGLOVE_SCENE_UPDATE_SCHEMA, FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME,
    foxglove_plan_update_json, foxglove_scene_update, foxglove_scene_update_json,
};
pub use units::{length_unit_label, metres_per_unit};
