//! The contour stage: a plan request in, the object model out. Given a
//! photo, it traces the part first (`pushgrasp-vision`).

use pushgrasp_core::Point;
use pushgrasp_events::{Event, Header, Message, ObjectModel, PlanRequest, Stage};

use crate::machine::{StageError, StageMachine};

/// Builds the object model (`S_I -> S_0 -> S_C`, candidates, resolved
/// parameters) from a plan request.
#[derive(Debug, Default)]
pub struct ContourStage {
    model: Option<ObjectModel>,
    memo: Option<ModelMemo>,
}

/// The last model a contour stage built and the request it was built from. A warm contour
/// process hands it from one run to the next: a workcell asks for the same part again and
/// again, and building the model (filtering the outline, the candidate grasps) is on the
/// path of every request. The model is a function of the request alone, so handing on the
/// one built before gives the same event, bit for bit. Cheap to clone (shared).
#[derive(Debug, Clone)]
pub struct ModelMemo(std::sync::Arc<Memo>);

#[derive(Debug)]
struct Memo {
    /// The request as its event encodes (under a fixed header): equal bytes are equal
    /// inputs down to the bits of every float, which `PartialEq` on `f64` does not say
    /// (`0.0 == -0.0`).
    request: Vec<u8>,
    model: ObjectModel,
    /// The planner's model the event was made from.
    planner: crate::machine::SharedModel,
}

impl ModelMemo {
    fn key(request: &PlanRequest) -> Vec<u8> {
        let header = Header::new("", Stage::Contour, 0, 0, "");
        pushgrasp_events::encode(&header, &Event::PlanRequest(Box::new(request.clone())))
    }
}

impl ContourStage {
    pub fn new() -> ContourStage {
        ContourStage::default()
    }

    /// The same stage, answering a request equal to `memo`'s with `memo`'s model.
    pub fn with_memo(mut self, memo: Option<ModelMemo>) -> ContourStage {
        self.memo = memo;
        self
    }

    /// The model built from the last request.
    pub fn model(&self) -> Option<&ObjectModel> {
        self.model.as_ref()
    }

    /// The planner's model behind [`ContourStage::model`], with its id (for
    /// [`crate::Machine::offer_model`]).
    pub fn planner_model(&self) -> Option<(&str, &crate::machine::SharedModel)> {
        let memo = self.memo.as_ref()?;
        let model = self.model.as_ref()?;
        (memo.0.model.model_id == model.model_id)
            .then(|| (model.model_id.as_str(), &memo.0.planner))
    }

    /// The last model built and its request (for the next run of a warm process).
    pub fn memo(&self) -> Option<&ModelMemo> {
        self.memo.as_ref()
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
        let key = ModelMemo::key(request);
        if let Some(ModelMemo(memo)) = self.memo.as_ref().filter(|m| m.0.request == key) {
            self.model = Some(memo.model.clone());
            return Ok(vec![Event::ObjectModel(Box::new(memo.model.clone()))]);
        }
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
        self.memo = Some(ModelMemo(std::sync::Arc::new(Memo {
            request: key,
            model: event.clone(),
            planner: std::sync::Arc::new(model),
        })));
        Ok(vec![Event::ObjectModel(Box::new(event))])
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
    use std::sync::Arc;

    use pushgrasp_events::ShapeInput;

    use super::*;
    use crate::machine::Outbox;

    /// An L-shaped part in millimetres, default parameters.
    fn request() -> PlanRequest {
        let vertices = [
            [0.0, 0.0],
            [120.0, 0.0],
            [120.0, 30.0],
            [30.0, 30.0],
            [30.0, 90.0],
        ];
        let shape = ShapeInput {
            vertices: [&vertices[..], &[[0.0, 90.0]]].concat(),
            center_of_mass: None,
            name: "ell".into(),
            units: "mm".into(),
        };
        let params = pushgrasp_core::PlanParams::default();
        PlanRequest {
            image: None,
            shape,
            params,
        }
    }

    fn model_of(stage: &mut ContourStage, request: &PlanRequest) -> ObjectModel {
        let mut plan = Outbox::new("contour-memo-test", Stage::Plan, 0);
        let (message, _) = plan.message(Event::PlanRequest(Box::new(request.clone())));
        match stage.handle(&message).unwrap().as_slice() {
            [Event::ObjectModel(m)] => ObjectModel::clone(m),
            other => panic!("expected the model, got {other:?}"),
        }
    }

    #[test]
    fn the_memo_of_the_same_request_answers_with_its_model_without_building_again() {
        let req = request();
        let mut first = ContourStage::new();
        let built = model_of(&mut first, &req);
        let memo = first.memo().cloned().unwrap();
        let mut second = ContourStage::new().with_memo(Some(memo.clone()));
        assert_eq!(model_of(&mut second, &req), built);
        let kept = second.memo().unwrap();
        assert!(Arc::ptr_eq(&kept.0, &memo.0), "the model was built again");
    }

    #[test]
    fn another_request_is_built_afresh_and_remembered_instead() {
        let req = request();
        let mut first = ContourStage::new();
        model_of(&mut first, &req);
        let memo = first.memo().cloned().unwrap();
        let mut other = req.clone();
        other.params.seed += 1;
        let mut second = ContourStage::new().with_memo(Some(memo.clone()));
        let got = model_of(&mut second, &other);
        assert_eq!(got, model_of(&mut ContourStage::new(), &other));
        assert_ne!(got, memo.0.model);
        assert_eq!(second.memo().unwrap().0.model, got);
    }

    #[test]
    fn the_planner_model_offered_is_the_one_the_event_reassembles_to() {
        let req = request();
        let mut stage = ContourStage::new();
        let event = model_of(&mut stage, &req);
        let (id, planner) = stage.planner_model().unwrap();
        assert_eq!(id, event.model_id);
        assert_eq!(**planner, event.to_model().unwrap());
        // Offered for its id, it is taken as it is; for another id, the event's own is built.
        let mut offer = Some((id.to_owned(), planner.clone()));
        let taken = crate::machine::planner_model(&mut offer, &event).unwrap();
        assert!(Arc::ptr_eq(&taken, planner));
        assert!(offer.is_none(), "an offer is used once");
        let mut stale = Some(("another model".to_owned(), planner.clone()));
        let built = crate::machine::planner_model(&mut stale, &event).unwrap();
        assert!(!Arc::ptr_eq(&built, planner));
        assert_eq!(*built, **planner);
    }

    #[test]
    fn requests_that_differ_only_in_the_sign_of_a_zero_are_not_the_same() {
        let mut a = request();
        a.shape.vertices[0][0] = 0.0;
        let mut b = a.clone();
        b.shape.vertices[0][0] = -0.0;
        assert_eq!(a, b, "PartialEq cannot tell them apart");
        assert_ne!(ModelMemo::key(&a), ModelMemo::key(&b));
    }
}
