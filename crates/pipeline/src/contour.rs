//! The contour stage: a plan request in, the object model out. Given a
//! photo, it traces the part first (`pushgrasp-vision`).

use pushgrasp_core::Point;
use pushgrasp_events::{Event, Message, ObjectModel, Stage};

use crate::machine::{StageError, StageMachine};

/// Builds the object model (`S_I -> S_0 -> S_C`, candidates, resolved
/// parameters) from a plan request.
#[derive(Debug, Default)]
pub struct ContourStage {
    model: Option<ObjectModel>,
}

impl ContourStage {
    pub fn new() -> ContourStage {
        ContourStage::default()
    }

    /// The model built from the last request.
    pub fn model(&self) -> Option<&ObjectModel> {
        self.model.as_ref()
    }
}

impl StageMachine for ContourStage {
    fn stage(&self) -> Stage {
        Stage::Contour
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        let Event::PlanRequest(request) = &input.event else {
            return Ok(Vec::new());
        };
        let mut vertices: Vec<Point> = request
            .shape
            .vertices
            .iter()
            .map(|&[x, y]| Point::new(x, y))
            .collect();
        let mut com = request.shape.center_of_mass.map(|[x, y]| Point::new(x, y));
        if let Some(image) = &request.image {
            let outline = trace(image, com)?;
            vertices = outline.nominal.vertices().to_vec();
            com = Some(outline.center_of_mass);
        }
        let model = pushgrasp_core::ObjectModel::build(&vertices, com, request.params.clone())
            .map_err(|e| StageError::InvalidRequest(e.to_string()))?;
        let event = ObjectModel::from_model(&model, &request.shape.name, &request.shape.units);
        self.model = Some(event.clone());
        Ok(vec![Event::ObjectModel(event)])
    }

    fn is_finished(&self) -> bool {
        self.model.is_some()
    }
}

/// Traces the part in `image` (with the user's centre of mass, if any).
fn trace(
    image: &pushgrasp_events::ImageInput,
    com: Option<Point>,
) -> Result<pushgrasp_vision::PartOutline, StageError> {
    let bad = |e: String| StageError::InvalidRequest(e);
    let options = pushgrasp_vision::ContourOptions {
        threshold: match image.threshold {
            Some(t) => pushgrasp_vision::Threshold::Fixed(t),
            None => pushgrasp_vision::Threshold::Otsu,
        },
        polarity: image.polarity.parse().map_err(bad)?,
        pick: image.pick.parse().map_err(bad)?,
        scale: image.scale,
        input_filter: image.input_filter,
        min_blob_fraction: image.min_blob_fraction,
        center_of_mass: com.map(|p| [p.x, p.y]),
        ..pushgrasp_vision::ContourOptions::default()
    };
    pushgrasp_vision::contour_bytes(&image.bytes, &options)
        .map_err(|e| StageError::InvalidRequest(e.to_string()))
}
