//! Kernels of systems with free rigid speeds (issue 14; docs/free-speeds.md).
//!
//! The state layout is the generic path's (`runtime/src/generic.rs`, "State
//! layout with free speeds"): `q = [elastic coordinates (kept fields in
//! order), one angle per free speed]`, `y = [q; qdot]`, a free speed's value
//! is its angle's rate `y[n + index]`. The equations are
//!
//! ```text
//! M(t, y) qdd + r(t, y) = 0
//! ```
//!
//! with every term lowered, monomial by monomial, into sparse entries
//! `c_g(t) * value * prod y[state]`: the coordinates (`q`, `qdot`) and the
//! free speeds' values (`w3^p`, `p` factors `y[n + index]`) are state
//! factors; an acceleration factor (`qdd_j` or `dw3`) names the entry's
//! mass-matrix column; the prescribed signals and inputs left varying by
//! the scene make the group factor `c_g(t)`, read from the motion source.
//! Forcing terms enter `r` negated. Coordinate-free constant entries of the
//! mass matrix are the constant `MASS`; the rest is added per call and the
//! matrix factorized (fixed-size LU), as for the order-3 `MQ` tables.

use crate::emit::{
    BakedValues, EmitError, EmitOptions, EmittedKernel, KernelSummary, doc, ident, lit, smatrix,
    svector, usize_lit,
};
use crate::plan::Factors;
use crate::specialize::{Specialized, fold_monomial, render_term, signal_name};
use kanegen_runtime::ir::TermKind;
use proc_macro2::TokenStream;
use quote::quote;
use std::collections::BTreeMap;

/// `(group, row, mass column or none, sorted state indices)`.
type Key = (usize, usize, Option<usize>, Vec<usize>);

/// A term's kernel value at row `i` and the factors' indices.
type KernelValue<'a> = dyn Fn(usize, &[usize]) -> f64 + 'a;

/// One monomial of a term, lowered.
struct Lowered {
    coeff: f64,
    group: usize,
    states: Vec<usize>,
    accel: Option<usize>,
}

#[allow(clippy::too_many_lines)]
pub(crate) fn emit_free_kernel(
    spec: &Specialized,
    opts: &EmitOptions<'_>,
) -> Result<EmittedKernel, EmitError> {
    let sys = &spec.system;
    let model = sys.model.clone();
    let speeds = kanegen_runtime::ir::free_speed_names(sys);
    let fail = |message: String| EmitError::FreeSpeedKernel {
        model: model.clone(),
        speeds: speeds.join(", "),
        message,
    };
    let Some(baked) = opts.baked else {
        return Err(fail(
            "kernels of free speeds need baked beam properties (`.constants(..)`); \
             run-time beam properties (`.runtime_constants()`) are not supported, \
             use the generic path"
                .into(),
        ));
    };
    let BakedValues {
        terms: matrices,
        outputs: out_matrices,
        output_tensors,
        damping,
        tensors,
    } = baked;
    if damping.is_some() {
        return Err(fail(
            "modal damping is not supported by the kernels of free speeds".into(),
        ));
    }
    let ty = ident(&opts.type_name, "the kernel's type name")?;
    // Layout.
    let counts = spec.modes.clone();
    let mut offsets = Vec::new();
    let mut n_e = 0;
    for c in &counts {
        offsets.push(n_e);
        n_e += c;
    }
    let nfree = speeds.len();
    let n = n_e + nfree;
    let nn = 2 * n;
    let field_index = |name: &str| sys.fields.iter().position(|f| f.name == name);
    let free_of = |signal: u8| sys.free_speeds.iter().position(|f| f.signal == signal);

    let mut groups: BTreeMap<Factors, usize> = BTreeMap::new();
    groups.insert(Vec::new(), 0);
    let mut group_list: Vec<Factors> = vec![Vec::new()];
    let mut entries: BTreeMap<Key, f64> = BTreeMap::new();
    let mut term_docs: Vec<String> = Vec::new();

    for (e, eq) in sys.equations.iter().enumerate() {
        let (row0, rows) = if let Some(a) = field_index(&eq.field) {
            (offsets[a], counts[a])
        } else if let Some(k) = speeds.iter().position(|s| s == &eq.field) {
            (n_e + k, 1)
        } else {
            continue;
        };
        for (t, term) in eq.terms.iter().enumerate() {
            let what = render_term(&eq.field, term, &sys.signals);
            let sign = if term.kind == TermKind::Forcing {
                -1.0
            } else {
                1.0
            };
            // The monomials, lowered.
            let mut lowered = Vec::new();
            for m in &term.motion.terms {
                let f = fold_monomial(m, &spec.signal_classes);
                if f.coeff == 0.0 {
                    continue;
                }
                if !f.parameters.is_empty() {
                    return Err(fail(format!(
                        "{what}: run-time constant signals are not supported by the kernels of \
                         free speeds (give the scene's value, or make the signal time-varying)"
                    )));
                }
                let mut states = Vec::new();
                let mut accel = None;
                let mut rest: Factors = Vec::new();
                for (s, p) in &f.varying {
                    match (free_of(s.signal), s.derivative) {
                        (Some(k), 0) => {
                            states.extend(std::iter::repeat_n(n + n_e + k, *p as usize));
                        }
                        (Some(k), 1) if *p == 1 && accel.is_none() => accel = Some(n_e + k),
                        (Some(_), _) => {
                            return Err(fail(format!(
                                "{what}: a free speed's rate to a power above 1, two free \
                                 rates in one monomial, or a second derivative"
                            )));
                        }
                        (None, _) => rest.push((s.clone(), *p)),
                    }
                }
                let next = group_list.len();
                let group = *groups.entry(rest.clone()).or_insert_with(|| {
                    group_list.push(rest);
                    next
                });
                lowered.push(Lowered {
                    coeff: f.coeff,
                    group,
                    states,
                    accel,
                });
            }
            if lowered.is_empty() {
                continue;
            }
            term_docs.push(what.clone());
            // The coordinate factors: (kept field offset, count, order).
            let mut factors = Vec::new();
            for c in term.factors() {
                let Some(b) = field_index(&c.field) else {
                    return Err(fail(format!("{what}: unknown field `{}`", c.field)));
                };
                if c.order > 2 {
                    return Err(EmitError::UnsupportedOrder {
                        model: model.clone(),
                        what,
                        order: c.order,
                    });
                }
                factors.push((offsets[b], counts[b], c.order));
            }
            if factors.iter().skip(1).any(|f| f.2 == 2) {
                return Err(fail(format!(
                    "{what}: an acceleration beyond the first factor"
                )));
            }
            // The kernel's values.
            let value: Box<KernelValue<'_>> = if term.products.is_empty() {
                let Some(m) = matrices.iter().find(|m| m.equation == e && m.term == t) else {
                    return Err(EmitError::KernelValue {
                        model: model.clone(),
                        what,
                        message: "no baked matrix".into(),
                    });
                };
                Box::new(move |i, idx| m.matrix[(i, idx.first().copied().unwrap_or(0))])
            } else {
                let Some(x) = tensors.iter().find(|x| x.equation == e && x.term == t) else {
                    return Err(EmitError::KernelValue {
                        model: model.clone(),
                        what,
                        message: "no baked tensor".into(),
                    });
                };
                Box::new(move |i, idx| {
                    let mut a = [i, 0, 0, 0];
                    for (p, j) in idx.iter().enumerate() {
                        a[p + 1] = *j;
                    }
                    x.tensor.get(a)
                })
            };
            let total: usize = factors.iter().map(|f| f.1).product();
            for i in 0..rows {
                for flat in 0..total {
                    // Multi-index over the factors, last fastest.
                    let mut idx = vec![0; factors.len()];
                    let mut r = flat;
                    for p in (0..factors.len()).rev() {
                        idx[p] = r % factors[p].1;
                        r /= factors[p].1;
                    }
                    let v = value(i, &idx);
                    if v == 0.0 {
                        continue;
                    }
                    if !v.is_finite() {
                        return Err(EmitError::KernelValue {
                            model: model.clone(),
                            what,
                            message: format!("value {v} at row {i}"),
                        });
                    }
                    let mut states = Vec::new();
                    let mut accel = None;
                    for (p, &(off, _, order)) in factors.iter().enumerate() {
                        match order {
                            0 => states.push(off + idx[p]),
                            1 => states.push(n + off + idx[p]),
                            _ => accel = Some(off + idx[p]),
                        }
                    }
                    for l in &lowered {
                        let acc = match (accel, l.accel) {
                            (Some(_), Some(_)) => {
                                return Err(fail(format!(
                                    "{what}: a free rate times an acceleration"
                                )));
                            }
                            (a, b) => a.or(b),
                        };
                        let mut st = states.clone();
                        st.extend(&l.states);
                        st.sort_unstable();
                        *entries.entry((l.group, row0 + i, acc, st)).or_default() +=
                            sign * l.coeff * v;
                    }
                }
            }
        }
    }
    entries.retain(|_, v| *v != 0.0);

    // Split: constant mass, state- or time-dependent mass, residual.
    let mut mass = vec![0.0; n * n];
    let mut mq = Vec::new();
    let mut res = Vec::new();
    for ((g, i, acc, st), v) in &entries {
        match acc {
            Some(j) if *g == 0 && st.is_empty() => mass[i * n + j] += v,
            Some(j) => mq.push((*g, *i, *j, st.clone(), *v)),
            None => res.push((*g, *i, st.clone(), *v)),
        }
    }
    // Outputs: each free speed and angle (the rigid motion first, as the
    // generic path and a scene's CSV order them), then the model's (wanted)
    // outputs.
    let mut out_entries: BTreeMap<(usize, Vec<usize>), f64> = BTreeMap::new();
    let coord_state = |c: &kanegen_runtime::ir::CoordRef, i: usize| {
        field_index(&c.field).map(|b| usize::from(c.order) * n + offsets[b] + i)
    };
    for m in out_matrices {
        let (r, c) = m.matrix.shape();
        for i in 0..r {
            for j in 0..c {
                let v = m.matrix[(i, j)];
                if v == 0.0 {
                    continue;
                }
                let mut st = Vec::new();
                for (p, cr) in m.coordinates.iter().enumerate() {
                    let ix = if p == 0 { i } else { j };
                    st.extend(coord_state(cr, ix));
                }
                st.sort_unstable();
                *out_entries.entry((m.output, st)).or_default() += v;
            }
        }
    }
    for x in output_tensors {
        let d = x.tensor.dims;
        for flat in 0..d.iter().product::<usize>() {
            let mut a = [0; 4];
            let mut r = flat;
            for p in (0..4).rev() {
                a[p] = r % d[p];
                r /= d[p];
            }
            let v = x.tensor.get(a);
            if v == 0.0 {
                continue;
            }
            let mut st = Vec::new();
            for (p, cr) in x.coordinates.iter().enumerate() {
                st.extend(coord_state(cr, a[p]));
            }
            st.sort_unstable();
            *out_entries.entry((x.output, st)).or_default() += v;
        }
    }
    out_entries.retain(|_, v| *v != 0.0);
    let mut out_names: Vec<String> = Vec::new();
    for (s, f) in speeds.iter().zip(&sys.free_speeds) {
        out_names.push(s.clone());
        out_names.push(f.angle.clone());
    }
    let n_free_out = out_names.len();
    out_names.extend(sys.outputs.iter().map(|o| o.name.clone()));

    // ---- tokens ----------------------------------------------------------
    let (n_l, nn_l) = (usize_lit(n), usize_lit(nn));
    let vec_n = svector(n);
    let vec_nn = svector(nn);
    let mat_nn = smatrix(n, n);
    let mat_rows = smatrix(n, nn);
    let sq_nn = smatrix(nn, nn);
    let ng = group_list.len();
    let ng_l = usize_lit(ng);
    let nsig = sys.signals.len();
    let nsig_l = usize_lit(nsig);
    let slice = |st: &[usize]| {
        let xs = st.iter().map(|x| usize_lit(*x));
        quote!(&[#(#xs),*])
    };
    let mq_rows = mq.iter().map(|(g, i, j, st, v)| {
        let (g, i, j, s, v) = (
            usize_lit(*g),
            usize_lit(*i),
            usize_lit(*j),
            slice(st),
            lit(*v),
        );
        quote!((#g, #i, #j, #s, #v))
    });
    let r_rows = res.iter().map(|(g, i, st, v)| {
        let (g, i, s, v) = (usize_lit(*g), usize_lit(*i), slice(st), lit(*v));
        quote!((#g, #i, #s, #v))
    });
    let o_rows = out_entries.iter().map(|((o, st), v)| {
        let (o, s, v) = (usize_lit(n_free_out + *o), slice(st), lit(*v));
        quote!((#o, #s, #v))
    });
    let mass_rows: Vec<TokenStream> = (0..n)
        .map(|r| {
            let xs = (0..n).map(|c| lit(mass[r * n + c]));
            quote!([#(#xs),*])
        })
        .collect();
    let group_names: Vec<String> = group_list
        .iter()
        .map(|g| {
            if g.is_empty() {
                "1".to_string()
            } else {
                g.iter()
                    .map(|(s, p)| {
                        let nm = signal_name(&sys.signals, s);
                        if *p == 1 { nm } else { format!("{nm}^{p}") }
                    })
                    .collect::<Vec<_>>()
                    .join(" ")
            }
        })
        .collect();
    let group_exprs = group_list.iter().map(|g| {
        let fs: Vec<TokenStream> = g
            .iter()
            .flat_map(|(s, p)| {
                let (k, d) = (
                    usize_lit(usize::from(s.signal)),
                    usize_lit(usize::from(s.derivative)),
                );
                std::iter::repeat_n(quote!(v[#k][#d]), *p as usize)
            })
            .collect();
        if fs.is_empty() {
            quote!(1.0)
        } else {
            let mut it = fs.into_iter();
            let first = it.next().unwrap_or_default();
            it.fold(first, |a, b| quote!(#a * #b))
        }
    });
    let group_body = if ng > 1 {
        quote! {
            let mut v = [[0.0f64; 2]; #nsig_l];
            self.motion.fill(t, &mut v);
            [#(#group_exprs),*]
        }
    } else {
        quote! {
            let _ = (t, &self.motion);
            [1.0]
        }
    };
    let mut coords: Vec<TokenStream> = sys
        .fields
        .iter()
        .zip(offsets.iter().zip(&counts))
        .map(|(f, (o, c))| {
            let (nm, o, c) = (&f.name, usize_lit(*o), usize_lit(*c));
            quote!((#nm, #o, #c))
        })
        .collect();
    let mut free_consts = Vec::new();
    for (k, (s, f)) in speeds.iter().zip(&sys.free_speeds).enumerate() {
        let (a, o) = (&f.angle, usize_lit(n_e + k));
        coords.push(quote!((#a, #o, 1)));
        free_consts.push(quote!((#s, #a, #o)));
    }
    let n_coords = usize_lit(coords.len());
    let nfree_l = usize_lit(nfree);
    let n_out = usize_lit(out_names.len());
    let n_free_l = usize_lit(n_free_out);
    let sig_names = &sys.signals;
    let free_outs = (0..nfree).map(|k| {
        let (a, b) = (usize_lit(2 * k), usize_lit(2 * k + 1));
        let (ys, ya) = (usize_lit(n + n_e + k), usize_lit(n_e + k));
        quote! {
            out[#a] = y[#ys];
            out[#b] = y[#ya];
        }
    });
    let varying: Vec<String> = {
        let mut v: Vec<String> = group_list
            .iter()
            .flatten()
            .map(|(s, _)| signal_name(&sys.signals, s))
            .collect();
        v.sort();
        v.dedup();
        v
    };
    let free_desc = speeds
        .iter()
        .zip(&sys.free_speeds)
        .enumerate()
        .map(|(k, (s, f))| {
            format!(
                "`{s}` (angle `{}` = `y[{}]`, speed `{s}` = `y[{}]`)",
                f.angle,
                n_e + k,
                n + n_e + k
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let fields_desc = sys
        .fields
        .iter()
        .zip(&counts)
        .map(|(f, c)| format!("{} ({c})", f.name))
        .collect::<Vec<_>>()
        .join(", ");
    let struct_doc = format!(
        "Model `{model}` (order {}), scene {}.\n\n\
         Free speeds: {free_desc}. The state is `y = [q; qdot]` ({nn} entries), `q` = the \
         elastic coordinates of {fields_desc} then one angle per free speed (the generic path's \
         layout); a free speed's value is its angle's rate.\n\n\
         `M(t, y) qdd + r(t, y) = 0`: {} terms lowered into {} mass entries (beside the \
         constant `MASS`) and {} residual entries in {ng} motion groups ({}); the mass matrix \
         depends on the state and is factorized (fixed-size LU) per evaluation. \
         `jacobian_at_inplace` is analytic; the system is not affine.\n\n\
         Read from the motion source: {}. Outputs: {}.",
        sys.order,
        spec.scene.summary_for(&sys.signals),
        term_docs.len(),
        mq.len(),
        res.len(),
        group_names.join(", "),
        if varying.is_empty() {
            "nothing".to_string()
        } else {
            varying.join(", ")
        },
        out_names.join(", "),
    );
    let sdoc = doc(&struct_doc);
    let mass_doc = doc(&format!(
        "The constant part of the mass matrix ({n} x {n}): the acceleration entries without \
         state factor or motion factor, of the terms:\n{}",
        term_docs
            .iter()
            .map(|t| format!("- `{t}`"))
            .collect::<Vec<_>>()
            .join("\n")
    ));
    let allow = quote!(#[allow(dead_code, clippy::approx_constant, clippy::excessive_precision, clippy::unreadable_literal, clippy::too_many_arguments, clippy::similar_names, clippy::too_many_lines, clippy::doc_markdown)]);
    let groups_doc = doc(&format!(
        "The motion groups' factors `c_g(t)`: {}.",
        group_names
            .iter()
            .map(|g| format!("`{g}`"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let tokens = quote! {
        #sdoc
        #[derive(Clone, Debug)]
        #allow
        pub struct #ty<M> {
            /// The prescribed motion and inputs.
            motion: M,
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> #ty<M> {
            /// State dimension `N` (twice the number of coordinates).
            pub const STATE_DIM: usize = #nn_l;
            /// The coordinates: `(name, offset in q, count)`, the kept fields then each free
            /// speed's angle.
            pub const COORDINATES: [(&'static str, usize, usize); #n_coords] = [#(#coords),*];
            /// The free speeds: `(speed, angle, index of the angle in q)`; the speed is
            /// `y[N / 2 + index]`.
            pub const FREE_SPEEDS: [(&'static str, &'static str, usize); #nfree_l] = [#(#free_consts),*];
            /// Output names, in the order `outputs_inplace` writes them.
            pub const OUTPUT_NAMES: [&'static str; #n_out] = [#(#out_names),*];
            /// The model's signals (motion and inputs), in the order the motion source fills
            /// them; a free speed's slot is never read.
            pub const SIGNALS: [&'static str; #nsig_l] = [#(#sig_names),*];
            #mass_doc
            pub const MASS: #mat_nn = ::kanegen_runtime::kernels::rows([#(#mass_rows),*]);
            /// Entries `(group, row, column, [state indices], value)` of the mass matrix:
            /// `M[row, column] += c_g * value * prod y[state]`.
            const MQ: &'static [(usize, usize, usize, &'static [usize], f64)] = &[#(#mq_rows),*];
            /// Entries `(group, row, [state indices], value)` of the residual:
            /// `r[row] += c_g * value * prod y[state]`.
            const R: &'static [(usize, usize, &'static [usize], f64)] = &[#(#r_rows),*];
            /// Entries `(output, [state indices], value)` of the model's outputs.
            const OUT: &'static [(usize, &'static [usize], f64)] = &[#(#o_rows),*];

            /// A kernel driven by `motion` (prescribed signals and inputs).
            #[must_use]
            pub const fn new(motion: M) -> Self {
                Self { motion }
            }

            /// The prescribed motion and inputs.
            pub fn motion(&self) -> &M {
                &self.motion
            }

            #groups_doc
            fn groups(&self, t: f64) -> [f64; #ng_l] {
                #group_body
            }

            fn mass_with(c: &[f64; #ng_l], y: &#vec_nn) -> #mat_nn {
                let mut m = Self::MASS;
                for &(g, i, j, s, v) in Self::MQ {
                    let mut p = c[g] * v;
                    for &k in s {
                        p *= y[k];
                    }
                    m[(i, j)] += p;
                }
                m
            }

            fn residual_with(c: &[f64; #ng_l], y: &#vec_nn) -> #vec_n {
                let mut r = <#vec_n>::zeros();
                for &(g, i, s, v) in Self::R {
                    let mut p = c[g] * v;
                    for &k in s {
                        p *= y[k];
                    }
                    r[i] += p;
                }
                r
            }

            /// The mass matrix `M(t, y)` of the coordinates and free speeds.
            #[must_use]
            pub fn mass_matrix_at(&self, t: f64, y: &#vec_nn) -> #mat_nn {
                Self::mass_with(&self.groups(t), y)
            }

            /// The residual `r(t, y)` (`M qdd + r = 0`).
            #[must_use]
            pub fn residual_at(&self, t: f64, y: &#vec_nn) -> #vec_n {
                Self::residual_with(&self.groups(t), y)
            }
        }

        #allow
        impl #ty<::kanegen_runtime::profile::BoundMotion> {
            /// A kernel driven by `motion`, bound by signal name to [`Self::SIGNALS`]
            /// (a signal or input it does not name is zero).
            ///
            /// # Errors
            /// `motion` names a signal the model does not have.
            pub fn from_motion(
                motion: &::kanegen_runtime::profile::Motion,
            ) -> ::core::result::Result<Self, ::kanegen_runtime::motion::UnknownSignal> {
                ::core::result::Result::Ok(Self::new(motion.bind(&Self::SIGNALS)?))
            }
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> ::kanegen_runtime::system::FirstOrderSystem for #ty<M> {
            type Dim = ::kanegen_runtime::nalgebra::Const<#nn_l>;

            fn dim(&self) -> Self::Dim {
                ::kanegen_runtime::nalgebra::Const
            }

            fn rhs_inplace(&self, t: f64, y: &#vec_nn, dy: &mut #vec_nn) {
                let c = self.groups(t);
                let r: #vec_n = -Self::residual_with(&c, y);
                let qdd: #vec_n = match Self::mass_with(&c, y).lu().solve(&r) {
                    ::core::option::Option::Some(x) => x,
                    ::core::option::Option::None => <#vec_n>::from_element(f64::NAN),
                };
                dy.fixed_rows_mut::<#n_l>(0).copy_from(&y.fixed_rows::<#n_l>(#n_l));
                dy.fixed_rows_mut::<#n_l>(#n_l).copy_from(&qdd);
            }

            /// The Jacobian at the zero state (the system is not affine: see
            /// `jacobian_at_inplace`).
            fn jacobian_inplace(&self, t: f64, jac: &mut #sq_nn) {
                let y = <#vec_nn>::zeros();
                self.jacobian_at_inplace(t, &y, jac);
            }

            fn jacobian_at_inplace(&self, t: f64, y: &#vec_nn, jac: &mut #sq_nn) {
                // qdd = -M(y)^-1 r(y): d qdd = -M^-1 (dM qdd + dr).
                let c = self.groups(t);
                let lu = Self::mass_with(&c, y).lu();
                let r: #vec_n = -Self::residual_with(&c, y);
                let qdd: #vec_n = match lu.solve(&r) {
                    ::core::option::Option::Some(x) => x,
                    ::core::option::Option::None => <#vec_n>::from_element(f64::NAN),
                };
                let mut d: #mat_rows = <#mat_rows>::zeros();
                for &(g, i, j, s, v) in Self::MQ {
                    let w = c[g] * v * qdd[j];
                    for (p, &k) in s.iter().enumerate() {
                        let mut e = w;
                        for (q, &l) in s.iter().enumerate() {
                            if q != p {
                                e *= y[l];
                            }
                        }
                        d[(i, k)] += e;
                    }
                }
                for &(g, i, s, v) in Self::R {
                    let w = c[g] * v;
                    for (p, &k) in s.iter().enumerate() {
                        let mut e = w;
                        for (q, &l) in s.iter().enumerate() {
                            if q != p {
                                e *= y[l];
                            }
                        }
                        d[(i, k)] += e;
                    }
                }
                let corr: #mat_rows = match lu.solve(&d) {
                    ::core::option::Option::Some(x) => x,
                    ::core::option::Option::None => <#mat_rows>::from_element(f64::NAN),
                };
                jac.fill(0.0);
                for i in 0..#n_l {
                    jac[(i, #n_l + i)] = 1.0;
                }
                jac.fixed_view_mut::<#n_l, #nn_l>(#n_l, 0).copy_from(&(-corr));
            }

            fn is_affine(&self) -> bool {
                false
            }
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> ::kanegen_runtime::system::Outputs for #ty<M> {
            type OutDim = ::kanegen_runtime::nalgebra::Const<#nn_l>;

            fn output_names(&self) -> &[&'static str] {
                &Self::OUTPUT_NAMES
            }

            fn outputs_inplace(&self, y: &#vec_nn, out: &mut [f64]) {
                out[#n_free_l..].fill(0.0);
                for &(o, s, v) in Self::OUT {
                    let mut p = v;
                    for &k in s {
                        p *= y[k];
                    }
                    out[o] += p;
                }
                #(#free_outs)*
            }
        }
    };
    let mut fields: Vec<(String, usize)> = sys
        .fields
        .iter()
        .zip(&counts)
        .map(|(f, c)| (f.name.clone(), *c))
        .collect();
    fields.extend(sys.free_speeds.iter().map(|f| (f.angle.clone(), 1)));
    let summary = KernelSummary {
        type_name: opts.type_name.clone(),
        scene: spec.scene.name.clone(),
        state_dim: nn,
        fields,
        time_invariant: false,
        varying,
        parameters: Vec::new(),
        groups: group_names,
        outputs: out_names,
        baked: true,
        order: sys.order,
        product_entries: mq.len() + res.len(),
    };
    Ok(EmittedKernel { tokens, summary })
}
