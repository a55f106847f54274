//! The viewer application: panels around the 3D view, over a [`ViewerState`].
//!
//! The same [`ViewerApp::ui`] runs in the window (eframe), headless ([`super::headless`]) and
//! in the tests (egui_kittest).

use std::sync::Arc;

use eframe::egui;
use eframe::egui_wgpu::RenderState;
use egui::{Key, Modifiers};
use egui_plot::{Legend, Line, Plot, PlotPoints, VLine};

use super::source::{SourceEvent, Worker, dependent_motions, flexion_steps_deg};
use super::state::{HeatmapQuantity, LIGAMENT_GROUPS, ViewerState};
use super::view3d::SceneView;
use crate::Result;
use crate::analysis::Motion;
use crate::model::KneeModel;
use crate::protocol::PassiveFlexion;
use crate::render::{Scene, View};
use crate::trajectory::{State, Trajectory};

/// Where the viewer's states come from.
#[derive(Debug, Clone, PartialEq)]
pub enum StateSource {
    /// Prescribed passive flexion computed on a worker thread, `steps` states from 0° to
    /// `max_flexion_deg` ([`super::source::PrescribedFlexion`]).
    PrescribedFlexion { max_flexion_deg: f64, steps: usize },
    /// Passive flexion solved to equilibrium on a worker thread, state by state.
    Solver(PassiveFlexion),
    /// A trajectory already in memory (e.g. read from a simulation output directory).
    Trajectory(Trajectory),
}

impl StateSource {
    /// Prescribed flexion 0–120° in 1° steps.
    pub fn prescribed() -> Self {
        StateSource::PrescribedFlexion {
            max_flexion_deg: 120.0,
            steps: 121,
        }
    }
}

impl Default for StateSource {
    /// One cycle of the paper's passive flexion (0 → 112° → 0 at 1°, §2.3.5), solved.
    fn default() -> Self {
        StateSource::Solver(PassiveFlexion {
            cycles: 1,
            ..PassiveFlexion::default()
        })
    }
}

/// Number keys 1–6 pick these camera presets.
const PRESET_KEYS: [(Key, View); 6] = [
    (Key::Num1, View::Anterior),
    (Key::Num2, View::Posterior),
    (Key::Num3, View::Medial),
    (Key::Num4, View::Lateral),
    (Key::Num5, View::Superior),
    (Key::Num6, View::Isometric),
];

/// Orbit per dragged point, radians.
const ORBIT_RAD_PER_POINT: f32 = 0.01;
/// Zoom per scrolled point: distance × (1 + this)^(−points).
const ZOOM_PER_POINT: f32 = 0.002;

/// The viewer: its state, the 3D view on the GPU, and the worker computing states.
pub struct ViewerApp {
    pub state: ViewerState,
    view: Option<SceneView>,
    worker: Option<Worker>,
    /// The 3D view's last error (a GPU failure), shown in place of the view.
    view_error: Option<String>,
    adapter_name: String,
    /// Flexion to show once every state is in (`--flexion`).
    initial_flexion_deg: Option<f64>,
    /// Where the 3D view was last drawn, points.
    scene_rect: Option<egui::Rect>,
    /// The computed source (re-run when a ligament leaves or rejoins the mechanics); `None`
    /// for a loaded trajectory.
    computed: Option<StateSource>,
    wake: Arc<dyn Fn() + Send + Sync>,
}

impl ViewerApp {
    /// The viewer of `model` drawing on `render_state`'s device (`None`: panels only, e.g.
    /// on a machine without any wgpu adapter). `wake` is called whenever a new state
    /// arrives from a worker thread (pass `egui::Context::request_repaint`).
    pub fn new(
        model: Arc<KneeModel>,
        source: StateSource,
        render_state: Option<&RenderState>,
        wake: impl Fn() + Send + Sync + 'static,
    ) -> Result<ViewerApp> {
        let wake: Arc<dyn Fn() + Send + Sync> = Arc::new(wake);
        let scene = Scene::from_model(&model);
        let state = ViewerState::new(model.clone(), &scene)?;
        let view = render_state
            .map(|rs| SceneView::new(rs, &scene))
            .transpose()?;
        let adapter_name = render_state
            .map(|rs| rs.adapter.get_info().name)
            .unwrap_or_else(|| "no GPU adapter".into());
        let mut app = ViewerApp {
            state,
            view,
            worker: None,
            view_error: None,
            adapter_name,
            initial_flexion_deg: None,
            scene_rect: None,
            computed: None,
            wake,
        };
        match source {
            StateSource::Trajectory(trajectory) => {
                for s in trajectory.states {
                    app.state.push_state(s);
                }
            }
            computed => {
                app.computed = Some(computed);
                app.start_worker();
            }
        }
        Ok(app)
    }

    /// (Re)compute the states of the current model on a worker thread.
    fn start_worker(&mut self) {
        let wake = self.wake.clone();
        let wake = move || wake();
        let model = self.state.model.clone();
        let worker = match &self.computed {
            Some(StateSource::PrescribedFlexion {
                max_flexion_deg,
                steps,
            }) => Worker::prescribed_flexion(
                model,
                flexion_steps_deg(0.0, *max_flexion_deg, *steps),
                wake,
            ),
            Some(StateSource::Solver(protocol)) => {
                Worker::solve_passive_flexion(model, *protocol, wake)
            }
            Some(StateSource::Trajectory(_)) | None => return,
        };
        self.state.trajectory.states.clear();
        self.state.computing = true;
        self.state.error = None;
        self.worker = Some(worker);
    }

    /// Take ligament `index` out of the mechanics (a rupture, a resection) or put it back, and
    /// recompute every state without (with) it; the view returns to the current flexion.
    pub fn set_in_mechanics(&mut self, index: usize, in_mechanics: bool) {
        if self.computed.is_none() {
            self.state.error =
                Some("a loaded simulation is fixed: simulate again without the ligament".into());
            return;
        }
        let mut model = (*self.state.model).clone();
        let Some(ligament) = model.file.ligaments.get_mut(index) else {
            return;
        };
        ligament.enabled = in_mechanics;
        self.state.model = Arc::new(model);
        self.initial_flexion_deg = Some(self.state.flexion_deg);
        self.start_worker();
    }

    /// Show `flexion_deg` once every state has arrived (at once for a loaded trajectory).
    pub fn with_flexion_deg(mut self, flexion_deg: f64) -> ViewerApp {
        if self.worker.is_some() {
            self.initial_flexion_deg = Some(flexion_deg);
        } else {
            self.state.set_flexion_deg(flexion_deg);
        }
        self
    }

    /// Take in the states the worker has sent.
    pub fn poll_source(&mut self) {
        let Some(worker) = &mut self.worker else {
            return;
        };
        for event in worker.poll() {
            match event {
                SourceEvent::State(s) => self.state.push_state(*s),
                SourceEvent::Finished => {
                    self.state.computing = false;
                    if let Some(flexion) = self.initial_flexion_deg.take() {
                        self.state.set_flexion_deg(flexion);
                    }
                }
                SourceEvent::Failed(e) => {
                    self.state.computing = false;
                    self.state.error = Some(e);
                }
            }
        }
        if worker.is_finished() {
            worker.join();
            self.worker = None;
        }
    }

    /// Block until the worker has sent everything (tests, screenshots).
    pub fn wait_for_states(&mut self) {
        while self.worker.is_some() {
            self.poll_source();
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }

    /// Where the 3D view was last drawn (points), `None` before the first frame.
    pub fn scene_rect(&self) -> Option<egui::Rect> {
        self.scene_rect
    }

    /// Frames the 3D view has actually drawn (unchanged frames are not redrawn).
    pub fn scene_draws(&self) -> u64 {
        self.view.as_ref().map_or(0, |v| v.draws)
    }

    /// One frame of the whole UI.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        self.poll_source();
        self.keyboard(ui.ctx());
        let dt_s = ui.input(|i| f64::from(i.stable_dt).min(0.1));
        self.state.advance(dt_s);
        if self.state.playback.playing || self.state.computing {
            ui.ctx().request_repaint();
        }
        let current = self.state.current();

        egui::Panel::top("controls").show(ui, |ui| self.controls(ui));
        let mechanics_change = egui::Panel::left("ligaments")
            .resizable(false)
            .show(ui, |ui| {
                ligament_panel(ui, &mut self.state, current.as_ref())
            })
            .inner;
        if let Some((index, in_mechanics)) = mechanics_change {
            self.set_in_mechanics(index, in_mechanics);
        }
        egui::Panel::bottom("plots")
            .resizable(false)
            .exact_size(190.0)
            .show(ui, |ui| plots(ui, &self.state));
        egui::CentralPanel::no_frame().show(ui, |ui| self.scene(ui));
    }

    /// Space plays and pauses, arrows step the flexion, 1–6 pick camera presets. The keys
    /// are consumed first so that no focused widget also acts on them — except while a text
    /// field (a slider's typed value) has the keyboard.
    fn keyboard(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        ctx.input_mut(|input| {
            if input.consume_key(Modifiers::NONE, Key::Space) {
                self.state.toggle_play();
            }
            if input.consume_key(Modifiers::NONE, Key::ArrowRight)
                || input.consume_key(Modifiers::NONE, Key::ArrowUp)
            {
                self.state.step_flexion(1);
            }
            if input.consume_key(Modifiers::NONE, Key::ArrowLeft)
                || input.consume_key(Modifiers::NONE, Key::ArrowDown)
            {
                self.state.step_flexion(-1);
            }
            for (key, view) in PRESET_KEYS {
                if input.consume_key(Modifiers::NONE, key) {
                    self.state.set_view(view);
                }
            }
        });
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        let state = &mut self.state;
        ui.horizontal(|ui| {
            let label = if state.playback.playing {
                "Pause"
            } else {
                "Play"
            };
            if ui.button(label).clicked() {
                state.toggle_play();
            }
            ui.checkbox(&mut state.playback.looping, "Loop");
            ui.add(
                egui::Slider::new(&mut state.playback.speed_deg_per_s, 1.0..=90.0)
                    .text("speed (°/s)")
                    .max_decimals(0),
            );
            ui.separator();
            let (lo, hi) = state.flexion_range_deg();
            let mut flexion = state.flexion_deg;
            let slider = ui.add_enabled(
                hi > lo,
                egui::Slider::new(&mut flexion, lo..=hi)
                    .text("flexion (°)")
                    .max_decimals(1),
            );
            if slider.changed() {
                state.set_flexion_deg(flexion);
            }
            ui.label(format!("flexion {:.1}°", state.flexion_deg));
        });
        ui.horizontal(|ui| {
            ui.label("camera");
            for (i, view) in View::ALL.iter().enumerate() {
                if ui
                    .button(format!("{} {}", i + 1, view_name(*view)))
                    .clicked()
                {
                    state.set_view(*view);
                }
            }
            ui.separator();
            egui::ComboBox::from_label("heatmap")
                .selected_text(state.heatmap.label())
                .show_ui(ui, |ui| {
                    for q in HeatmapQuantity::ALL {
                        ui.selectable_value(&mut state.heatmap, q, q.label());
                    }
                });
            ui.add_enabled(
                state.heatmap != HeatmapQuantity::None,
                egui::Slider::new(&mut state.heatmap_max_mm, 0.1..=10.0)
                    .text("scale max (mm)")
                    .logarithmic(true),
            );
            ui.separator();
            let n = state.trajectory.states.len();
            let status = match (&state.error, state.computing) {
                (Some(e), _) => format!("error: {e}"),
                (None, true) => format!("computing… {n} states"),
                (None, false) => format!("{n} states"),
            };
            ui.label(status);
            ui.label(format!("· {}", self.adapter_name));
        });
    }

    fn scene(&mut self, ui: &mut egui::Ui) {
        let rect = ui.available_rect_before_wrap();
        self.scene_rect = Some(rect);
        let response = ui.allocate_rect(rect, egui::Sense::drag());
        if response.dragged() {
            let d = response.drag_delta();
            self.state
                .orbit
                .orbit(-d.x * ORBIT_RAD_PER_POINT, d.y * ORBIT_RAD_PER_POINT);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.state.orbit.zoom((1.0 + ZOOM_PER_POINT).powf(-scroll));
            }
        }
        let ppp = ui.ctx().pixels_per_point();
        let size_px = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        let Some(view) = &mut self.view else {
            ui.put(rect, egui::Label::new("no GPU adapter: no 3D view"));
            return;
        };
        match view.texture(&self.state.frame_state(), &self.state.camera(), size_px) {
            Ok(texture) => {
                self.view_error = None;
                egui::Image::new(egui::load::SizedTexture::new(texture, rect.size()))
                    .paint_at(ui, rect);
            }
            Err(e) => {
                let message = format!("3D view: {e}");
                if self.view_error.as_ref() != Some(&message) {
                    eprintln!("kneesim view: {message}");
                }
                ui.put(rect, egui::Label::new(&message));
                self.view_error = Some(message);
            }
        }
    }
}

fn view_name(view: View) -> &'static str {
    match view {
        View::Anterior => "anterior",
        View::Posterior => "posterior",
        View::Medial => "medial",
        View::Lateral => "lateral",
        View::Superior => "superior",
        View::Isometric => "isometric",
    }
}

/// One checkbox per group and per ligament, each ligament with its force and strain now; a
/// ligament's context menu takes it out of the mechanics (or back): that request is returned.
fn ligament_panel(
    ui: &mut egui::Ui,
    state: &mut ViewerState,
    current: Option<&State>,
) -> Option<(usize, bool)> {
    ui.heading("Ligaments");
    let readout = |i: usize, in_mechanics: bool| {
        if !in_mechanics {
            return "removed".to_string();
        }
        current
            .and_then(|s| s.ligaments.get(i))
            .map(|l| format!("{:6.1} N {:5.1} %", l.force_n, 100.0 * l.strain))
            .unwrap_or_default()
    };
    let mut change = None;
    let mut ligament_row = |ui: &mut egui::Ui, state: &mut ViewerState, i: usize| {
        ui.horizontal(|ui| {
            ui.add_space(8.0);
            // The ligament's colour in the force plot.
            let (swatch, _) = ui.allocate_exact_size(egui::vec2(8.0, 8.0), egui::Sense::hover());
            ui.painter().rect_filled(swatch, 1.0, series_color(i));
            let name = state.trajectory.ligaments[i].clone();
            let in_mechanics = state.model.file.ligaments.get(i).is_some_and(|l| l.enabled);
            ui.checkbox(&mut state.ligament_visible[i], name.as_str())
                .context_menu(|ui| {
                    let action = if in_mechanics {
                        format!("Remove {name} from mechanics")
                    } else {
                        format!("Restore {name} to mechanics")
                    };
                    if ui.button(action).clicked() {
                        change = Some((i, !in_mechanics));
                        ui.close();
                    }
                });
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                ui.monospace(readout(i, in_mechanics));
            });
        });
    };
    egui::ScrollArea::vertical().show(ui, |ui| {
        ui.set_min_width(230.0);
        for group in &LIGAMENT_GROUPS {
            let members = state.group_members(group);
            if members.is_empty() {
                continue;
            }
            let mixed = state.group_visible(group).is_none();
            // A mixed group shows unchecked, so that a click shows every member.
            let mut all = state.group_visible(group).unwrap_or(false);
            if ui
                .add(egui::Checkbox::new(&mut all, group.name).indeterminate(mixed))
                .changed()
            {
                state.set_group_visible(group, all);
            }
            for i in members {
                ligament_row(ui, state, i);
            }
        }
        let others = state.ungrouped_ligaments();
        if !others.is_empty() {
            ui.label("other");
            for i in others {
                ligament_row(ui, state, i);
            }
        }
    });
    change
}

/// Colour of series `i` of a plot: egui_plot's automatic palette, fixed by index.
fn series_color(i: usize) -> egui::Color32 {
    // The golden angle spreads hues evenly for any count (as egui_plot's auto colours do).
    let hue = (i as f32 * 0.618_034).fract();
    egui::ecolor::Hsva::new(hue, 0.85, 0.5, 1.0).into()
}

/// The five dependent motions (two plots: degrees and millimetres) and the ligament forces
/// against flexion, the current angle marked.
fn plots(ui: &mut egui::Ui, state: &ViewerState) {
    let flexion: Vec<f64> = state
        .trajectory
        .states
        .iter()
        .map(State::flexion_deg)
        .collect();
    let series = |values: Vec<f64>| -> PlotPoints<'static> {
        flexion
            .iter()
            .zip(values)
            .map(|(&x, y)| [x, y])
            .collect::<Vec<_>>()
            .into()
    };
    let motion = |k: usize| -> Vec<f64> {
        state
            .trajectory
            .states
            .iter()
            .map(|s| dependent_motions(s)[k])
            .collect()
    };
    let marker = VLine::new("current", state.flexion_deg).color(egui::Color32::RED);
    let plot = |id: &'static str, y_label: &'static str| {
        Plot::new(id)
            .x_axis_label("flexion (°)")
            .y_axis_label(y_label)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
    };
    ui.columns(3, |columns| {
        plot("rotations", "°")
            .legend(Legend::default())
            .show(&mut columns[0], |p| {
                for k in 0..2 {
                    p.line(
                        Line::new(Motion::ALL[k].column(), series(motion(k)))
                            .color(series_color(k)),
                    );
                }
                p.vline(marker.clone());
            });
        plot("translations", "mm")
            .legend(Legend::default())
            .show(&mut columns[1], |p| {
                for k in 2..5 {
                    p.line(
                        Line::new(Motion::ALL[k].column(), series(motion(k)))
                            .color(series_color(k)),
                    );
                }
                p.vline(marker.clone());
            });
        // Fifteen series: no legend; each ligament's swatch in the panel gives its colour.
        plot("forces", "N").show(&mut columns[2], |p| {
            for (i, name) in state.trajectory.ligaments.iter().enumerate() {
                if !state.ligament_visible[i] {
                    continue;
                }
                let forces = state
                    .trajectory
                    .states
                    .iter()
                    .map(|s| s.ligaments.get(i).map_or(0.0, |l| l.force_n))
                    .collect();
                p.line(Line::new(format!("{name} (N)"), series(forces)).color(series_color(i)));
            }
            p.vline(marker.clone());
        });
    });
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        ViewerApp::ui(self, ui);
    }
}
