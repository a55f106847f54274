//! The playback controls: play, loop and speed, the flexion and step sliders, the camera
//! presets and the heatmap. Everything they edit is the shared [`ViewerState`], so they own
//! no state of their own.

use eframe::egui;

use super::state::{HeatmapQuantity, ViewerState, load_label};
use crate::export::content::flexion_label;
use crate::render::View;

/// The three rows of playback controls.
pub fn playback_controls(ui: &mut egui::Ui, state: &mut ViewerState) {
    ui.horizontal(|ui| play_and_flexion_row(ui, state));
    ui.horizontal(|ui| step_row(ui, state));
    ui.horizontal(|ui| {
        ui.label("camera");
        for (i, view) in View::ALL.iter().enumerate() {
            if ui.button(format!("{} {}", i + 1, view.name())).clicked() {
                state.set_view(*view);
            }
        }
        ui.separator();
        heatmap_controls(ui, state);
    });
}

fn play_and_flexion_row(ui: &mut egui::Ui, state: &mut ViewerState) {
    let label = if state.playback.playing {
        "Pause"
    } else {
        "Play"
    };
    if ui.button(label).clicked() {
        state.toggle_play();
    }
    ui.checkbox(&mut state.playback.looping, "Loop");
    // Playback runs through the steps while a step is shown, else through the flexion.
    let (speed, text) = match state.step {
        Some(_) => (&mut state.playback.speed_steps_per_s, "speed (steps/s)"),
        None => (&mut state.playback.speed_deg_per_s, "speed (°/s)"),
    };
    ui.add(
        egui::Slider::new(speed, 1.0..=90.0)
            .text(text)
            .max_decimals(0),
    );
    ui.separator();
    let (lo, hi) = state.flexion_range_deg();
    let mut flexion = state.flexion_deg;
    let slider = ui.add_enabled(
        hi > lo,
        egui::Slider::new(&mut flexion, lo..=hi)
            .text("flexion (°)")
            .max_decimals(1)
            // Clamping every frame would round a shown 29.999…° to 30.0 and count
            // that as the user's move (ending a step or the following).
            .clamping(egui::SliderClamping::Edits),
    );
    if slider.changed() {
        state.set_flexion_deg(flexion);
    }
    ui.label(format!("flexion {}", flexion_label(state.flexion_deg)));
}

/// Every computed state in order: a laxity test's load ramp at its fixed flexion.
fn step_row(ui: &mut egui::Ui, state: &mut ViewerState) {
    let last = state.trajectory.states.len().saturating_sub(1);
    let mut step = state.nearest_step().unwrap_or(0);
    let slider = ui.add_enabled(
        last > 0,
        egui::Slider::new(&mut step, 0..=last).text("step"),
    );
    if slider.changed() {
        state.set_step(step);
    }
    if let Some(shown) = state.step.and_then(|i| state.trajectory.states.get(i)) {
        ui.label(format!(
            "step {} · cycle {} · {}",
            shown.step,
            shown.cycle,
            shown.phase.name()
        ));
        ui.label(format!(
            "load: {}",
            load_label(&shown.load, state.model.file.side)
        ));
    }
}

fn heatmap_controls(ui: &mut egui::Ui, state: &mut ViewerState) {
    egui::ComboBox::from_label("heatmap")
        .selected_text(state.heatmap.label())
        .show_ui(ui, |ui| {
            for q in HeatmapQuantity::ALL {
                ui.selectable_value(&mut state.heatmap, q, q.label());
            }
        });
    match state.heatmap_max_mut() {
        Some((max, unit)) => {
            ui.add(
                egui::Slider::new(max, 0.1..=20.0)
                    .text(format!("scale max ({unit})"))
                    .logarithmic(true),
            );
        }
        None => {
            ui.add_enabled(
                false,
                egui::Slider::new(&mut 0.0, 0.0..=1.0).text("scale max"),
            );
        }
    }
}
