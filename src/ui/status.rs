//! The status line: how many states there are (or the source's error) and the last live
//! solve's time; the GPU adapter drawing the view is named on hover only (a renderer's name
//! means nothing in a clinic).

use eframe::egui;

use super::state::ViewerState;

/// The status line and what only it shows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusLine {
    /// The name of the GPU adapter drawing the 3D view.
    pub adapter_name: String,
}

impl StatusLine {
    /// The status of `state`, in a horizontal `ui`.
    pub fn ui(&self, ui: &mut egui::Ui, state: &ViewerState) {
        let n = state.trajectory.states.len();
        let status = match (&state.error, state.computing) {
            (Some(e), _) => format!("error: {e}"),
            (None, true) => format!("computing… {n} states"),
            (None, false) => format!("{n} states"),
        };
        ui.label(status)
            .on_hover_text(format!("3D view drawn by {}", self.adapter_name));
        for line in state.model.estimates() {
            ui.label(format!("· {line}"));
        }
        if let Some(ms) = state.live_solve_ms {
            ui.label(format!("· live solve {ms:.1} ms"));
        }
    }
}
