//! The viewer's protocol and scenario choice: which steps the worker solves, on which
//! variant of the model.

use crate::Result;
use crate::model::KneeModel;
use crate::protocol::{PassiveFlexion, ProtocolStep};

/// The protocols the viewer can solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProtocolChoice {
    /// The paper's passive flexion (§2.3.5) with these settings.
    PassiveFlexion(PassiveFlexion),
}

impl ProtocolChoice {
    /// The choices offered in the protocol menu.
    pub fn all() -> Vec<ProtocolChoice> {
        vec![ProtocolChoice::PassiveFlexion(PassiveFlexion {
            cycles: 1,
            ..PassiveFlexion::default()
        })]
    }

    pub fn label(&self) -> String {
        match self {
            ProtocolChoice::PassiveFlexion(p) => format!(
                "passive flexion 0–{}° ({} cycle{})",
                p.max_flexion_deg,
                p.cycles,
                if p.cycles == 1 { "" } else { "s" }
            ),
        }
    }

    /// Whether `other` is the same protocol (settings aside): the menu's selection.
    pub fn same_kind(&self, other: &ProtocolChoice) -> bool {
        std::mem::discriminant(self) == std::mem::discriminant(other)
    }

    /// The commanded steps, in order.
    pub fn steps(&self) -> Result<Vec<ProtocolStep>> {
        match self {
            ProtocolChoice::PassiveFlexion(p) => p.steps(),
        }
    }
}

/// A variant of the knee the protocol runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// The model as imported.
    Intact,
    /// Both ACL bundles ruptured: aACL and pACL carry no force (paper §2.3.1's bundles).
    AclDeficient,
}

impl Scenario {
    pub const ALL: [Scenario; 2] = [Scenario::Intact, Scenario::AclDeficient];

    pub fn label(self) -> &'static str {
        match self {
            Scenario::Intact => "intact",
            Scenario::AclDeficient => "ACL-deficient",
        }
    }

    /// `model` changed into this scenario (a clone: the imported model stays as it was).
    pub fn apply(self, model: &KneeModel) -> KneeModel {
        let mut model = model.clone();
        if self == Scenario::AclDeficient {
            for ligament in &mut model.file.ligaments {
                if ["aACL", "pACL"].contains(&ligament.name.as_str()) {
                    ligament.enabled = false;
                }
            }
        }
        model
    }
}
