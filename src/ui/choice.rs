//! The viewer's protocol and scenario choice: which steps the worker solves, on which
//! variant of the model. The protocols and scenarios are [`crate::protocol`]'s own (passive
//! flexion, the clinical laxity tests, scenario files); the viewer only names them.

use std::path::Path;
use std::sync::Arc;

use crate::Result;
use crate::model::{KneeModel, Side};
use crate::protocol::laxity::{ClinicalProtocol, DEFAULT_STEPS_PER_RAMP, LaxityProtocol};
use crate::protocol::scenario;
use crate::protocol::{PassiveFlexion, ProtocolStep};

/// The protocols the viewer can solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProtocolChoice {
    /// The paper's passive flexion (§2.3.5) with these settings.
    PassiveFlexion(PassiveFlexion),
    /// A clinical laxity test (drawer, varus–valgus, rotation, or all of them: laxity),
    /// `kneesim simulate --protocol`.
    Clinical(ClinicalProtocol),
}

impl ProtocolChoice {
    /// The choices offered in the protocol menu.
    pub fn all() -> Vec<ProtocolChoice> {
        vec![
            ProtocolChoice::PassiveFlexion(PassiveFlexion {
                cycles: 1,
                ..PassiveFlexion::default()
            }),
            ProtocolChoice::Clinical(ClinicalProtocol::Drawer),
            ProtocolChoice::Clinical(ClinicalProtocol::VarusValgus),
            ProtocolChoice::Clinical(ClinicalProtocol::Rotation),
            ProtocolChoice::Clinical(ClinicalProtocol::Laxity),
        ]
    }

    pub fn label(&self) -> String {
        match self {
            ProtocolChoice::PassiveFlexion(p) => format!(
                "passive flexion 0–{}° ({} cycle{})",
                p.max_flexion_deg,
                p.cycles,
                if p.cycles == 1 { "" } else { "s" }
            ),
            ProtocolChoice::Clinical(c) => c.name().to_string(),
        }
    }

    /// Whether `other` is the same protocol (passive flexion's settings aside): the menu's
    /// selection.
    pub fn same_kind(&self, other: &ProtocolChoice) -> bool {
        match (self, other) {
            (ProtocolChoice::PassiveFlexion(_), ProtocolChoice::PassiveFlexion(_)) => true,
            (ProtocolChoice::Clinical(a), ProtocolChoice::Clinical(b)) => a == b,
            _ => false,
        }
    }

    /// Whether its states are unloaded, one per flexion angle, so that angles between steps
    /// can be solved live (a laxity test holds the flexion while its load ramps).
    pub fn solves_between_steps(&self) -> bool {
        matches!(self, ProtocolChoice::PassiveFlexion(_))
    }

    /// The commanded steps on a `side` knee, in order.
    pub fn steps(&self, side: Side) -> Result<Vec<ProtocolStep>> {
        match self {
            ProtocolChoice::PassiveFlexion(p) => p.steps(),
            ProtocolChoice::Clinical(c) => {
                LaxityProtocol::clinical(*c, DEFAULT_STEPS_PER_RAMP)?.steps(side)
            }
        }
    }
}

/// A variant of the knee the protocol runs on.
#[derive(Debug, Clone, PartialEq)]
pub enum Scenario {
    /// The model as imported.
    Intact,
    /// Both ACL bundles ruptured: aACL and pACL carry no force.
    AclDeficient,
    /// A scenario file (`kneesim simulate --scenario FILE`, docs/protocols.md).
    File(Arc<scenario::Scenario>),
}

/// The ACL-deficient knee as a scenario file: a rupture of both bundles.
const ACL_DEFICIENT_TOML: &str = "remove = [\"aACL\", \"pACL\"]\n";

impl Scenario {
    /// The built-in choices.
    pub fn built_in() -> [Scenario; 2] {
        [Scenario::Intact, Scenario::AclDeficient]
    }

    pub fn label(&self) -> String {
        match self {
            Scenario::Intact => scenario::INTACT.to_string(),
            Scenario::AclDeficient => "ACL-deficient".to_string(),
            Scenario::File(s) => s.name.clone(),
        }
    }

    /// Read a scenario file (errors name it).
    pub fn read(path: &Path) -> Result<Scenario> {
        Ok(Scenario::File(Arc::new(scenario::Scenario::read(path)?)))
    }

    /// `model` changed into this scenario (a copy: the opened model stays as it was), by
    /// [`scenario::Scenario::apply`].
    pub fn apply(&self, model: &KneeModel) -> Result<KneeModel> {
        let file = match self {
            Scenario::Intact => return Ok(model.clone()),
            Scenario::AclDeficient => Arc::new(scenario::Scenario::parse(
                ACL_DEFICIENT_TOML,
                "acl-deficient",
                Path::new("ACL-deficient"),
            )?),
            Scenario::File(s) => s.clone(),
        };
        Ok(file.apply(model)?.0)
    }
}
