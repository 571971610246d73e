//! `kanegen export state-space`: `A, B, C, D` of a time-invariant scene.
//!
//! The scene's system, specialized as `kanegen simulate` runs it, is
//! `M q'' + G q' + K q = F + sum_u F_u u` with `x = [q; qdot]`, so
//!
//! ```text
//! x' = A x + B u + f,   A = [[0, I], [-M^-1 K, -M^-1 G]],
//!                       B = [[0], [M^-1 F_u]],   f = [0; M^-1 F]
//! y  = C x + D u + y_offset
//! ```
//!
//! - **Time.** `A` needs constant coefficients: every motion factor that
//!   survives the scene's specialization must be constant (a constant spin,
//!   a constant acceleration: `v1 = 25 t` drives only the constant `dv1`).
//!   A scene whose coefficients vary is refused, naming the signals, unless
//!   `at` is given: then the coefficients are *frozen* at that time (the
//!   profiles' values and rates at `t = at`). That is a frozen-time
//!   linearization, exact for the instant only; it is not a time average,
//!   and its poles say nothing certain about the stability of the
//!   time-varying system.
//! - **Inputs.** `u` holds, for each signal of kind `"input"` (in the model's
//!   signal order), its value and then its rate (`w3`, `dw3`). A forcing
//!   term whose motion factor is linear in one input value or rate, times
//!   constants, gives a column of `B`. An input that multiplies the state
//!   (`w3^2` in a stiffness correction, `w3` in a Coriolis term) or appears
//!   nonlinearly (`w3^2`, `w3 dw3` in a forcing) would make `A` depend on
//!   `u`, which `x' = A x + B u` cannot carry: that is an error naming the
//!   input and the term. With no inputs, `B` and `D` are `[]`.
//! - **Forcing.** A nonzero constant forcing (a constant axial acceleration
//!   `dv1`, a constant spin's centrifugal load on the axial field) makes the
//!   system affine; it is carried in `f`, never dropped. Where `A` is
//!   invertible the equilibrium is `x_eq = -A^-1 f` and the deviation
//!   `z = x - x_eq` obeys `z' = A z + B u` from `z0 = x0 - x_eq`; tools that
//!   want the affine form exactly can append `f` as a column of `B` driven
//!   by a constant input 1.
//! - **Outputs.** `C` is each output's linear part; an output's constant
//!   part goes to `y_offset` (zero for the shipped models). An output with
//!   a quadratic part (HDV's `tip_u1` carries the axial shortening
//!   `-1/2 int u2'^2`) is linearized about `x = 0`, i.e. the quadratic part
//!   is left out; such outputs are listed in `linearized_outputs`. Outputs
//!   do not depend on the motion signals, so `D` is zero.

use kanegen::scene_file::Signal;
use kanegen::specialize::{fold_monomial, render_term, signal_name};
use kanegen_runtime::system::{FirstOrderSystem as _, Outputs};
use nalgebra::{DMatrix, DVector};

use super::{input_names, input_signals, state_names};
use crate::run::{Specialize, assemble_with, initial_state};
use crate::{Error, Scene};

/// The state-space form of a scene (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    /// `2n x 2n`.
    pub a: DMatrix<f64>,
    /// `2n x p` (p = twice the number of input signals).
    pub b: DMatrix<f64>,
    /// `m x 2n`: the outputs' linear parts.
    pub c: DMatrix<f64>,
    /// `m x p`, zero.
    pub d: DMatrix<f64>,
    /// The constant forcing (affine term), `2n`.
    pub f: DVector<f64>,
    /// The outputs' constant parts, `m`.
    pub y_offset: DVector<f64>,
    /// The scene's initial state.
    pub x0: DVector<f64>,
    /// Names of the state ([`super::state_names`]).
    pub states: Vec<String>,
    /// Names of the inputs ([`super::input_names`]).
    pub inputs: Vec<String>,
    /// Names of the outputs.
    pub outputs: Vec<String>,
    /// Outputs whose quadratic part `C` leaves out.
    pub linearized_outputs: Vec<String>,
    /// The model (`hdv`, `cl`, or a description's path).
    pub model: String,
    /// The scene file, as given.
    pub scene: String,
    /// The time the coefficients were frozen at, if any.
    pub at: Option<f64>,
}

/// The name of a signal's profile kind, as a scene file spells it.
fn kind_name(sig: &Signal) -> &'static str {
    match sig {
        Signal::Zero => "zero",
        Signal::Constant { .. } => "constant",
        Signal::Ramp { .. } => "ramp",
        Signal::SpinUp { .. } => "spin-up",
        Signal::OneMinusCos { .. } => "one-minus-cos",
        Signal::Sine { .. } => "sine",
        Signal::Table { .. } => "table",
        Signal::Input => "input",
    }
}

/// `M^-1 X` by Cholesky (the mass matrix is symmetric positive definite),
/// falling back to LU for a description whose mass is not symmetric.
fn solve_mass(m: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if let Some(ch) = m.clone().cholesky() {
        return Some(ch.solve(x));
    }
    m.clone().lu().solve(x)
}

/// The state-space form of a scene, optionally frozen at time `at`.
///
/// # Errors
/// A scene that cannot be assembled; a time-varying scene without `at`
/// (naming the signals); an input that multiplies the state or appears
/// nonlinearly (naming the input and the term); a bad `at`; a singular mass
/// matrix or a non-finite entry.
pub fn state_space(scene: &Scene, at: Option<f64>) -> Result<StateSpace, Error> {
    let here = |what: &str| Error::new(format!("{}: export state-space: {what}", scene.file));
    if let Some(t) = at
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(here(&format!(
            "`--at {t}`: the time must be a finite number >= 0"
        )));
    }
    let asm = assemble_with(scene, Specialize::Scene)?;
    let derived = &asm.derived;
    let sys = &asm.system;
    // `A, B` are the linear equations; a scene of order > 1 keeps products
    // of the state in its terms, which a matrix cannot hold (freezing them
    // would silently export the order-1 model instead).
    if !sys.is_affine() {
        return Err(here(&format!(
            "`order = {}`: the equations keep products of the coordinates and their rates ({} nonlinear terms), and A, B, C, D describe only linear ones; export the scene with `order = 1` (the linearization about the undeformed state)",
            scene.order(),
            sys.product_terms().len()
        )));
    }
    let signals = &derived.signals;
    let inputs = input_signals(scene, signals);
    let input_of = |s: u8| inputs.iter().position(|(k, _)| *k == usize::from(s));
    let classes = &asm
        .specialized
        .as_ref()
        .ok_or_else(|| {
            Error::new("internal error: export state-space: the scene was not specialized")
        })?
        .signal_classes;
    let t = at.unwrap_or(0.0);
    sys.motion()
        .covers(t, t)
        .map_err(|e| here(&format!("at t = {t}: {e}")))?;
    let values = sys.motion_values(t);
    let n = sys.coordinate_count();
    let p = 2 * inputs.len();
    let offset = |field: &str| {
        sys.coordinate_layout()
            .iter()
            .find(|b| b.field == field)
            .map_or(0, |b| b.offset)
    };

    // Sort every surviving motion monomial: time-varying (a signal other
    // than an input whose value or rate varies), carried by `B` (linear in
    // one input, in a forcing term), or refused. Monomials free of inputs
    // are in `K(t)`, `G(t)` and `F(t)` below (the inputs' profiles are zero
    // there).
    let mut varying: Vec<String> = Vec::new();
    let mut forcing_u = DMatrix::zeros(n, p);
    for tm in sys.term_matrices() {
        let term = &derived.equations[tm.equation].terms[tm.term];
        let what = || render_term(&tm.row_field, term, signals);
        for m in &tm.motion.terms {
            let folded = fold_monomial(m, classes);
            if folded.coeff == 0.0 {
                continue;
            }
            for (s, _) in &folded.varying {
                if input_of(s.signal).is_none() {
                    let name = signals[usize::from(s.signal)].clone();
                    if !varying.contains(&name) {
                        varying.push(name);
                    }
                }
            }
            let in_inputs: Vec<_> = m
                .factors
                .iter()
                .filter(|(s, _)| input_of(s.signal).is_some())
                .collect();
            let Some((first, _)) = in_inputs.first() else {
                continue;
            };
            let input = signal_name(signals, first);
            if term.coordinate.is_some() {
                return Err(here(&format!(
                    "the input `{input}` multiplies the state in the term `{}`: x' = A x + B u cannot carry a coefficient that depends on an input; make `{}` a prescribed motion instead of kind = \"input\"",
                    what(),
                    signals[usize::from(first.signal)]
                )));
            }
            let [(s, 1)] = in_inputs.as_slice() else {
                return Err(here(&format!(
                    "the input `{input}` enters the term `{}` nonlinearly: x' = A x + B u carries only forcing linear in one input value or rate; make `{}` a prescribed motion instead of kind = \"input\"",
                    what(),
                    signals[usize::from(first.signal)]
                )));
            };
            let Some(k) = input_of(s.signal) else {
                continue;
            };
            let column = 2 * k + usize::from(s.derivative);
            let coeff = m
                .factors
                .iter()
                .filter(|(f, _)| input_of(f.signal).is_none())
                .fold(m.coeff.to_f64(), |acc, (f, pow)| {
                    acc * values[usize::from(f.signal)][usize::from(f.derivative)]
                        .powi(i32::try_from(*pow).unwrap_or(i32::MAX))
                });
            let row = offset(&tm.row_field);
            let mut dest = forcing_u.view_mut((row, column), (tm.matrix.nrows(), 1));
            dest += tm.matrix.column(0) * coeff;
        }
    }
    if at.is_none() && !varying.is_empty() {
        let list: Vec<String> = varying
            .iter()
            .map(|name| {
                format!(
                    "`{name}` varies in time ({})",
                    kind_name(&scene.signal(name))
                )
            })
            .collect();
        return Err(here(&format!(
            "{}: state-space needs a time-invariant scene; give `--at TIME` to freeze the coefficients at one time (a frozen-time linearization)",
            list.join(", ")
        )));
    }

    let mass = sys.mass_matrix();
    let mut rhs = DMatrix::zeros(n, 2 * n + 1 + p);
    rhs.columns_mut(0, n).copy_from(&sys.stiffness_at(t));
    rhs.columns_mut(n, n).copy_from(&sys.gyroscopic_at(t));
    rhs.column_mut(2 * n).copy_from(&sys.forcing_at(t));
    rhs.columns_mut(2 * n + 1, p).copy_from(&forcing_u);
    let solved = solve_mass(mass, &rhs).ok_or_else(|| here("the mass matrix is singular"))?;
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, n), (n, n)).fill_with_identity();
    a.view_mut((n, 0), (n, 2 * n))
        .copy_from(&(-solved.columns(0, 2 * n)));
    let mut f = DVector::zeros(2 * n);
    f.rows_mut(n, n).copy_from(&solved.column(2 * n));
    let mut b = DMatrix::zeros(2 * n, p);
    b.view_mut((n, 0), (n, p))
        .copy_from(&solved.columns(2 * n + 1, p));

    // Outputs are polynomials of degree <= 2 in the state: the constant is
    // y(0), the linear part the central difference (y(e_j) - y(-e_j)) / 2,
    // exact for such polynomials (the quadratic part cancels).
    let outputs: Vec<String> = sys.output_names().iter().map(ToString::to_string).collect();
    let y_offset = DVector::from_vec(sys.evaluate_outputs(&DVector::zeros(2 * n)));
    let mut c = DMatrix::zeros(outputs.len(), 2 * n);
    for j in 0..2 * n {
        let mut e = DVector::zeros(2 * n);
        e[j] = 1.0;
        let plus = sys.evaluate_outputs(&e);
        e[j] = -1.0;
        let minus = sys.evaluate_outputs(&e);
        for (k, (yp, ym)) in plus.iter().zip(&minus).enumerate() {
            c[(k, j)] = 0.5 * (yp - ym);
        }
    }
    let kept = |field: &str| sys.coordinate_layout().iter().any(|b| b.field == field);
    let linearized_outputs = derived
        .outputs
        .iter()
        .filter(|o| {
            o.terms
                .iter()
                .any(|t| t.coordinates.len() == 2 && t.coordinates.iter().all(|c| kept(&c.field)))
        })
        .map(|o| o.name.clone())
        .collect();

    let mut buf = vec![0.0; outputs.len()];
    let x0 = initial_state(scene, &asm, &mut buf)?;
    let ss = StateSpace {
        a,
        b,
        d: DMatrix::zeros(outputs.len(), p),
        c,
        f,
        y_offset,
        x0,
        states: state_names(sys.coordinate_layout()),
        inputs: input_names(signals, &inputs),
        outputs,
        linearized_outputs,
        model: scene.model.clone(),
        scene: scene.file.clone(),
        at,
    };
    for (name, m) in [("A", &ss.a), ("B", &ss.b), ("C", &ss.c)] {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(here(&format!(
                "{name} has a non-finite entry (an ill-conditioned mass matrix?)"
            )));
        }
    }
    if ss.f.iter().chain(ss.x0.iter()).any(|v| !v.is_finite()) {
        return Err(here("the forcing or the initial state is not finite"));
    }
    Ok(ss)
}

/// A matrix as a list of rows; `[]` when it has no columns (no inputs) or
/// no rows. `-0.0` is written `0.0` (the sign of a zero carries nothing).
fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    if m.ncols() == 0 {
        return Vec::new();
    }
    m.row_iter()
        .map(|r| r.iter().map(|v| v + 0.0).collect())
        .collect()
}

impl StateSpace {
    /// The JSON text (see the module documentation and the README): one
    /// object, keys in a fixed order, each matrix row on one line. Every
    /// value is written by serde_json; only the layout (where the line
    /// breaks go) is chosen here, because serde_json's pretty printer puts
    /// every number of a matrix on its own line.
    ///
    /// # Errors
    /// Serialization failed (it cannot for finite numbers).
    pub fn to_json(&self) -> Result<String, Error> {
        use serde_json::{Value, json, to_string};
        let version = env!("CARGO_PKG_VERSION");
        let vector = |v: &DVector<f64>| json!(v.iter().map(|x| x + 0.0).collect::<Vec<f64>>());
        let scalars: Vec<(&str, Value)> = vec![
            (
                "generated",
                json!(format!(
                    "@generated by kanegen {version} (`kanegen export state-space`) from the scene {} (model {}); do not edit",
                    self.scene, self.model
                )),
            ),
            ("generator", json!(format!("kanegen {version}"))),
            ("model", json!(self.model)),
            ("scene", json!(self.scene)),
            ("at", json!(self.at)),
            ("states", json!(self.states)),
            ("inputs", json!(self.inputs)),
            ("outputs", json!(self.outputs)),
            ("linearized_outputs", json!(self.linearized_outputs)),
            ("x0", vector(&self.x0)),
            ("f", vector(&self.f)),
            ("y_offset", vector(&self.y_offset)),
        ];
        let mut parts = Vec::new();
        for (key, value) in scalars {
            parts.push(format!("  {}: {}", to_string(key)?, to_string(&value)?));
        }
        for (key, m) in [
            ("A", &self.a),
            ("B", &self.b),
            ("C", &self.c),
            ("D", &self.d),
        ] {
            let r = rows(m);
            let body = if r.is_empty() {
                "[]".to_string()
            } else {
                let lines = r.iter().map(to_string).collect::<Result<Vec<_>, _>>()?;
                format!("[\n    {}\n  ]", lines.join(",\n    "))
            };
            parts.push(format!("  {}: {body}", to_string(key)?));
        }
        Ok(format!("{{\n{}\n}}\n", parts.join(",\n")))
    }
}

/// The state-space JSON text of a scene, optionally frozen at time `at`
/// ([`state_space`], [`StateSpace::to_json`]).
///
/// # Errors
/// As [`state_space`].
pub fn state_space_json(scene: &Scene, at: Option<f64>) -> Result<String, Error> {
    state_space(scene, at)?.to_json()
}
