//! The contour stage: a plan request in, the object model out.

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
        let vertices: Vec<Point> = request
            .shape
            .vertices
            .iter()
            .map(|&[x, y]| Point::new(x, y))
            .collect();
        let com = request.shape.center_of_mass.map(|[x, y]| Point::new(x, y));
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
