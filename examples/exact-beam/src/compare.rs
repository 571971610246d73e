//! The same scene run by kanegen's engine, and the error measures of the
//! study.
//!
//! The scene is written as TOML text, exactly what a user would put in a
//! scene file, and run through `kanegen_engine::run` (what `kanegen
//! simulate` does), so the comparison exercises the product's own path.

use std::path::Path;

use kanegen_engine::Scene;

use crate::model::Beam;
use crate::motion::Motion;
use crate::{Error, Response};

/// What to ask kanegen for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    /// kanegen's model: `hdv` or the path of a description with fields
    /// `s`, `u2`, `u3` and the constants `L, rho, EA, EIzz, EIyy`.
    pub model: &'static str,
    /// The beam.
    pub beam: Beam,
    /// The motion.
    pub motion: Motion,
    /// Mode count of the axial and the in-plane bending field (`u3` gets
    /// none: the motions are planar and `u3` is uncoupled).
    pub modes: usize,
    /// The model order: 1 is today's linear HDV (no `order` key is written);
    /// another value writes the scene key `order = K`.
    pub order: usize,
    /// End time, s.
    pub t_end: f64,
    /// Output interval, s.
    pub output_every: f64,
}

impl Request {
    /// The scene file text.
    #[must_use]
    pub fn scene_text(&self) -> String {
        let b = &self.beam;
        let motion = match self.motion {
            Motion::Rest => String::new(),
            Motion::SpinUp {
                final_rate,
                ramp_time,
            } => format!(
                "w3 = {{ kind = \"spin-up\", final = {final_rate:?}, ramp_time = {ramp_time:?} }}\n"
            ),
            Motion::Lateral {
                amplitude,
                frequency,
            } => format!(
                "v2 = {{ kind = \"one-minus-cos\", amplitude = {amplitude:?}, frequency = {frequency:?} }}\n"
            ),
        };
        let order = if self.order == 1 {
            String::new()
        } else {
            format!("order = {}\n", self.order)
        };
        format!(
            "model = {:?}\n{order}\
             [beam]\nlength = {:?}\nmass_per_length = {:?}\nea = {:?}\nei_zz = {:?}\nei_yy = {:?}\n\
             [modes]\naxial = {m}\nu2 = {m}\nu3 = 0\n\
             [motion]\n{motion}\
             [solve]\nt_end = {:?}\nmethod = \"auto\"\nrtol = 1e-10\natol = 1e-12\noutput_every = {:?}\n\
             outputs = [\"tip_u1\", \"tip_u2\"]\n",
            self.model,
            b.length,
            b.rho,
            b.ea,
            b.ei,
            b.ei,
            self.t_end,
            self.output_every,
            m = self.modes,
        )
    }

    /// Run the scene through the engine: the output times and `tip_u2`.
    ///
    /// # Errors
    /// [`Error::Engine`] if the engine refuses the scene (e.g. an order it
    /// does not support) or the run fails or stops early.
    pub fn run(&self) -> Result<(Vec<f64>, Vec<f64>), Error> {
        let name = format!("exact-beam comparison (order {})", self.order);
        let scene = Scene::parse(&self.scene_text(), &name, Path::new("."))
            .map_err(|e| kanegen_engine::Error::new(e.to_string()))?;
        let history = kanegen_engine::run(&scene, &|_| {})?;
        if let Some(stop) = &history.stop {
            return Err(kanegen_engine::Error::new(format!(
                "{name}: the run stopped early: {stop:?}"
            ))
            .into());
        }
        let u2 = history
            .column("tip_u2")
            .ok_or_else(|| kanegen_engine::Error::new(format!("{name}: no output tip_u2")))?;
        Ok((history.times, u2))
    }
}

/// How far a model's `tip_u2` is from the exact beam's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Comparison {
    /// `max_t |tip_u2|` of the exact beam, m.
    pub peak_exact: f64,
    /// `max_t |tip_u2|` of the model, m.
    pub peak_model: f64,
    /// `|peak_model - peak_exact| / peak_exact`.
    pub err_peak_rel: f64,
    /// `max_t |model - exact| / peak_exact`.
    pub err_max_rel: f64,
}

/// Compare on a common time grid.
///
/// # Errors
/// [`Error::Input`] if the grids differ or the exact peak is zero.
pub fn compare(exact: &Response, times: &[f64], u2: &[f64]) -> Result<Comparison, Error> {
    if times.len() != exact.times.len()
        || times
            .iter()
            .zip(&exact.times)
            .any(|(a, b)| (a - b).abs() > 1e-9 * (1.0 + b.abs()))
    {
        return Err(Error::Input(format!(
            "the model's output times ({} rows) differ from the exact beam's ({} rows)",
            times.len(),
            exact.times.len()
        )));
    }
    let peak_exact = exact.peak_u2();
    if peak_exact <= 0.0 || !peak_exact.is_finite() {
        return Err(Error::Input("the exact beam's tip does not move".into()));
    }
    let peak_model = u2.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let err_max = exact
        .tip_u2
        .iter()
        .zip(u2)
        .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
    Ok(Comparison {
        peak_exact,
        peak_model,
        err_peak_rel: (peak_model - peak_exact).abs() / peak_exact,
        err_max_rel: err_max / peak_exact,
    })
}
