//! LIBERO's goal predicates (`On`, `In`, `Open`, `TurnOn`) with its thresholds
//! (`libero-facts.md` §1, "How the predicates work").

use serde::{Deserialize, Serialize};

use crate::sim::World;

/// Drawer slide value below which a drawer counts as open (metres).
pub const OPEN_BELOW: f32 = -0.14;
/// Knob angle at or above which the stove is on (radians).
pub const TURN_ON_AT: f32 = 0.5;
/// xy distance under which `On(a, object)` holds.
pub const ON_OBJECT_XY: f32 = 0.03;

/// Where `On` puts something.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Place {
    /// On another object.
    Object(String),
    /// On a site of a body; `fixture` sites also need contact with that body.
    Site {
        /// The body holding the site.
        body: String,
        /// The site name.
        site: String,
        /// Whether contact with the body is required (fixture sites).
        fixture: bool,
    },
}

/// A goal term.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Predicate {
    /// `(On a place)`.
    On(String, Place),
    /// `(In a site)`, the site given as (body, site).
    In(String, String, String),
    /// `(Open drawer)`.
    Open(String),
    /// `(Turnon knob)`.
    TurnOn(String),
}

impl Predicate {
    /// Evaluates the predicate on a world; unknown names evaluate to false.
    pub fn holds(&self, w: &World) -> bool {
        match self {
            Predicate::On(a, Place::Object(b)) => on_object(w, a, b),
            Predicate::On(a, Place::Site { body, site, fixture }) => on_site(w, a, body, site, *fixture),
            Predicate::In(a, body, site) => in_site(w, a, body, site),
            Predicate::Open(d) => w.body(d).and_then(|b| b.joint_value()).is_some_and(|q| q < OPEN_BELOW),
            Predicate::TurnOn(k) => w.body(k).and_then(|b| b.joint_value()).is_some_and(|q| q >= TURN_ON_AT),
        }
    }
}

fn on_object(w: &World, a: &str, b: &str) -> bool {
    let (Some(ia), Some(ib)) = (w.body_index(a), w.body_index(b)) else { return false };
    let (pa, pb) = (w.bodies()[ia].pose.pos, w.bodies()[ib].pose.pos);
    pb.z <= pa.z && (pa.truncate() - pb.truncate()).length() < ON_OBJECT_XY && w.in_contact(ia, ib)
}

fn on_site(w: &World, a: &str, body: &str, site: &str, fixture: bool) -> bool {
    let (Some(ia), Some(ib)) = (w.body_index(a), w.body_index(body)) else { return false };
    let Some((sp, s)) = w.bodies()[ib].site_pose(site) else { return false };
    let d = sp.rot.conjugate() * (w.bodies()[ia].pose.pos - sp.pos);
    let inside = d.z > s.z - 0.005 && d.z < s.z + 0.10 && d.x.abs() < s.x && d.y.abs() < s.y;
    inside && (!fixture || w.in_contact(ia, ib))
}

fn in_site(w: &World, a: &str, body: &str, site: &str) -> bool {
    let (Some(ia), Some(ib)) = (w.body_index(a), w.body_index(body)) else { return false };
    let Some((sp, s)) = w.bodies()[ib].site_pose(site) else { return false };
    let d = sp.rot.conjugate() * (w.bodies()[ia].pose.pos - sp.pos);
    d.x.abs() < s.x && d.y.abs() < s.y && d.z < s.z && d.z > -s.z - 0.01
}
