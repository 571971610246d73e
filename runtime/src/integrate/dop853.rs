//! DOP853: Dormand-Prince 8(5,3) with 7th-order dense output, after
//! Hairer's `dop853.f` (Hairer, Norsett & Wanner, Solving ODEs I, Sec. II.5
//! and II.6). 12 stages per trial step (11 new evaluations, stage 1 is the
//! previous step's last), one more for `f(t + h, y1)` on acceptance, and 3
//! for the dense output, evaluated only when a step is first interpolated.
//! Error estimate: Hairer's blend of the 5th- and 3rd-order embedded
//! estimates. See [`super::dormand_prince`] for why this is not the
//! `differential-equations` crate's DOP853 (its dense output is wrong).

use nalgebra::{DefaultAllocator, Dim, OVector, allocator::Allocator};

use super::dormand_prince::{
    Controller, Stiffness, dist2, first_step, h_max, rhs, trial_step, weight,
};
use super::{Kernel, SolveError, SolverOptions, Stats};
use crate::system::FirstOrderSystem;

// Coefficients of dop853.f (0-based: stage j here is Hairer's stage j + 1).
// Nodes and coupling of the 12 stages; stage 12 is at c = 1.
const C: [f64; 12] = [
    0.0,
    5.260_015_195_876_773E-2,
    7.890_022_793_815_16E-2,
    1.183_503_419_072_274E-1,
    2.816_496_580_927_726E-1,
    3.333_333_333_333_333E-1,
    0.25E+00,
    3.076_923_076_923_077E-1,
    6.512_820_512_820_513E-1,
    0.6E+00,
    8.571_428_571_428_571E-1,
    1.0,
];
const A: [[f64; 12]; 12] = [
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [
        5.260_015_195_876_773E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        1.972_505_698_453_79E-2,
        5.917_517_095_361_37E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        2.958_758_547_680_685E-2,
        0.0,
        8.876_275_643_042_054E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        2.413_651_341_592_667E-1,
        0.0,
        -8.845_494_793_282_861E-1,
        9.248_340_032_617_92E-1,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        3.703_703_703_703_703_5E-2,
        0.0,
        0.0,
        1.708_286_087_294_738_6E-1,
        1.254_676_875_668_224_2E-1,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        3.7109375E-2,
        0.0,
        0.0,
        1.702_522_110_195_440_5E-1,
        6.021_653_898_045_596E-2,
        -1.7578125E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        3.709_200_011_850_479E-2,
        0.0,
        0.0,
        1.703_839_257_122_399_8E-1,
        1.072_620_304_463_732_8E-1,
        -1.531_943_774_862_440_2E-2,
        8.273_789_163_814_023E-3,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        6.241_109_587_160_757E-1,
        0.0,
        0.0,
        -3.360_892_629_446_941_4,
        -8.682_193_468_417_26E-1,
        2.759_209_969_944_671E1,
        2.015_406_755_047_789_4E1,
        -4.348_988_418_106_996E1,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        4.776_625_364_382_643_4E-1,
        0.0,
        0.0,
        -2.488_114_619_971_667_7,
        -5.902_908_268_368_43E-1,
        2.123_005_144_818_119_3E1,
        1.527_923_363_288_242_3E1,
        -3.328_821_096_898_486E1,
        -2.033_120_170_850_862_7E-2,
        0.0,
        0.0,
        0.0,
    ],
    [
        -9.371_424_300_859_873E-1,
        0.0,
        0.0,
        5.186_372_428_844_064,
        1.091_437_348_996_729_5,
        -8.149_787_010_746_927,
        -1.852_006_565_999_696E1,
        2.273_948_709_935_050_5E1,
        2.493_605_552_679_652_3,
        -3.046_764_471_898_219_6,
        0.0,
        0.0,
    ],
    [
        2.273_310_147_516_538,
        0.0,
        0.0,
        -1.053_449_546_673_725E1,
        -2.000_872_058_224_862_5,
        -1.795_893_186_311_88E1,
        2.794_888_452_941_996E1,
        -2.858_998_277_135_023_5,
        -8.872_856_933_530_63,
        1.236_056_717_579_430_3E1,
        6.433_927_460_157_636E-1,
        0.0,
    ],
];
/// 8th-order weights.
const B: [f64; 12] = [
    5.429_373_411_656_876_5E-2,
    0.0,
    0.0,
    0.0,
    0.0,
    4.450_312_892_752_409,
    1.891_517_899_314_500_3,
    -5.801_203_960_010_585,
    3.111_643_669_578_199E-1,
    -1.521_609_496_625_161E-1,
    2.013_654_008_040_303_4E-1,
    4.471_061_572_777_259E-2,
];
/// 3rd-order weights (`bhh1..3`), for the second error estimate.
const BHH: [f64; 12] = [
    2.440_944_881_889_764E-1,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    7.338_466_882_816_118E-1,
    0.0,
    0.0,
    2.205_882_352_941_176_6E-2,
];
/// 8th-minus-5th-order error weights (`er1..er12`).
const ER: [f64; 12] = [
    1.312_004_499_419_488E-2,
    0.0,
    0.0,
    0.0,
    0.0,
    -1.225_156_446_376_204_4,
    -4.957_589_496_572_502E-1,
    1.664_377_182_454_986_4,
    -3.503_288_487_499_736_6E-1,
    3.341_791_187_130_175E-1,
    8.192_320_648_511_571E-2,
    -2.235_530_786_388_629_4E-2,
];
/// Nodes of the extra stages 14-16 (stage 13 is `f(t + h, y1)`).
const CX: [f64; 3] = [0.1E+00, 0.2E+00, 7.777_777_777_777_778E-1];
/// Their coupling, over stages 1-12, `f(t + h, y1)`, and the earlier extras.
const AX: [[f64; 16]; 3] = [
    [
        5.616_750_228_304_795_4E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        2.535_002_102_166_248_3E-1,
        -2.462_390_374_708_025E-1,
        -1.241_914_232_638_163_7E-1,
        1.532_917_982_787_656_8E-1,
        8.201_052_295_634_69E-3,
        7.567_897_660_545_699E-3,
        -8.298E-3,
        0.0,
        0.0,
        0.0,
    ],
    [
        3.183_464_816_350_214E-2,
        0.0,
        0.0,
        0.0,
        0.0,
        2.830_090_967_236_677_6E-2,
        5.354_198_830_743_856_6E-2,
        -5.492_374_857_139_099E-2,
        0.0,
        0.0,
        -1.083_473_286_972_493_2E-4,
        3.825_710_908_356_584E-4,
        -3.404_650_086_874_045_6E-4,
        1.413_124_436_746_325E-1,
        0.0,
        0.0,
    ],
    [
        -4.288_963_015_837_919_4E-1,
        0.0,
        0.0,
        0.0,
        0.0,
        -4.697_621_415_361_164,
        7.683_421_196_062_599,
        4.068_989_818_397_11,
        3.567_271_874_552_811E-1,
        0.0,
        0.0,
        0.0,
        -1.399_024_165_159_014_5E-3,
        2.947_514_789_152_772_4,
        -9.150_958_472_179_87,
        0.0,
    ],
];
/// Dense-output coefficients `d4*..d7*` (rows give `cont[4..8]`), over the same 16 stages.
const D: [[f64; 16]; 4] = [
    [
        -8.428_938_276_109_013,
        0.0,
        0.0,
        0.0,
        0.0,
        5.667_149_535_193_777E-1,
        -3.068_949_945_949_891_7,
        2.384_667_656_512_07,
        2.117_034_582_445_028,
        -8.713_915_837_779_73E-1,
        2.240_437_430_260_788_3,
        6.315_787_787_694_688E-1,
        -8.899_033_645_133_331E-2,
        1.814_850_552_085_472_7E1,
        -9.194_632_392_478_356,
        -4.436_036_387_594_894,
    ],
    [
        1.042_750_864_257_913_4E1,
        0.0,
        0.0,
        0.0,
        0.0,
        2.422_834_917_752_581_7E2,
        1.652_004_517_172_702_8E2,
        -3.745_467_547_226_902E2,
        -2.211_366_685_312_530_6E1,
        7.733_432_668_472_264,
        -3.067_408_473_108_939_8E1,
        -9.332_130_526_430_229,
        1.569_723_812_177_084_5E1,
        -3.113_940_321_956_517_8E1,
        -9.352_924_358_844_48,
        3.581_684_148_639_408E1,
    ],
    [
        1.998_505_324_200_243_3E1,
        0.0,
        0.0,
        0.0,
        0.0,
        -3.870_373_087_493_518E2,
        -1.891_781_381_951_675_8E2,
        5.278_081_592_054_236E2,
        -1.157_390_253_995_963E1,
        6.881_232_694_696_3,
        -1.000_605_096_691_083_8,
        7.777_137_798_053_443E-1,
        -2.778_205_752_353_508,
        -6.019_669_523_126_412E1,
        8.432_040_550_667_716E1,
        1.199_229_113_618_279E1,
    ],
    [
        -2.569_393_346_270_375E1,
        0.0,
        0.0,
        0.0,
        0.0,
        -1.541_897_486_902_364_3E2,
        -2.315_293_791_760_455E2,
        3.576_391_179_106_141E2,
        9.340_532_418_362_432E1,
        -3.745_832_313_645_163E1,
        1.040_996_495_089_623E2,
        2.984_029_342_666_05E1,
        -4.353_345_659_001_114E1,
        9.632_455_395_918_828E1,
        -3.917_726_167_561_544E1,
        -1.497_268_362_579_856_4E2,
    ],
];

/// Stages of the DOP853 trial step.
const S: usize = 12;

/// The DOP853 kernel. `k` holds the trial step's stages (`k[0] = f(t, y)`),
/// `acc` those of the last accepted step, swapped in on acceptance, so a
/// rejected trial after an accepted step leaves its dense output intact.
pub(crate) struct Dop853<D: Dim>
where
    DefaultAllocator: Allocator<D>,
{
    rtol: f64,
    atol: f64,
    t: f64,
    y: OVector<f64, D>,
    /// Next trial step (from the controller).
    h: f64,
    t_prev: f64,
    y_prev: OVector<f64, D>,
    /// Size of the last accepted step.
    h_acc: f64,
    k: [OVector<f64, D>; S],
    acc: [OVector<f64, D>; S],
    y_new: OVector<f64, D>,
    f_new: OVector<f64, D>,
    y_stage: OVector<f64, D>,
    /// Stages 14-16, for the dense output.
    extra: [OVector<f64, D>; 3],
    /// Hairer's `rcont`: `cont[0..4]` the cubic Hermite part, `cont[4..8]`
    /// the 7th-order correction.
    cont: [OVector<f64, D>; 8],
    dense_ready: bool,
    accepted: usize,
    /// Evaluations made at setup beyond `f(t0, y0)` (the initial-step
    /// estimate), charged to the first step's [`Stats`].
    pending_evals: usize,
    ctrl: Controller,
    stiff: Stiffness,
}

/// Stage `j` of the 16 that the dense output combines: the accepted step's
/// 12, `f(t, y)` at its end, and the extras computed so far.
fn stage<'a, D: Dim>(
    acc: &'a [OVector<f64, D>; S],
    f_end: &'a OVector<f64, D>,
    extra: &'a [OVector<f64, D>],
    j: usize,
) -> &'a OVector<f64, D>
where
    DefaultAllocator: Allocator<D>,
{
    match j {
        0..S => &acc[j],
        S => f_end,
        _ => &extra[j - S - 1],
    }
}

impl<D: Dim> Dop853<D>
where
    DefaultAllocator: Allocator<D>,
{
    pub(crate) fn new<Sys>(
        sys: &Sys,
        t0: f64,
        y0: &OVector<f64, D>,
        t_end: f64,
        options: &SolverOptions,
    ) -> Result<Self, SolveError>
    where
        Sys: FirstOrderSystem<Dim = D>,
        DefaultAllocator: Allocator<D, D>,
    {
        let z = || y0.clone();
        let mut k: [OVector<f64, D>; S] = std::array::from_fn(|_| z());
        rhs(sys, t0, y0, &mut k[0], 0)?;
        let h_max = h_max(options.h_max, t0, t_end);
        let (mut y1, mut f1) = (z(), z());
        let (h, pending_evals) =
            first_step(sys, t0, y0, &k[0], 8, options, h_max, &mut y1, &mut f1)?;
        Ok(Dop853 {
            rtol: options.rtol,
            atol: options.atol,
            t: t0,
            y: z(),
            h,
            t_prev: t0,
            y_prev: z(),
            h_acc: 0.0,
            k,
            acc: std::array::from_fn(|_| z()),
            y_new: y1,
            f_new: f1,
            y_stage: z(),
            extra: std::array::from_fn(|_| z()),
            cont: std::array::from_fn(|_| z()),
            dense_ready: false,
            accepted: 0,
            pending_evals,
            ctrl: Controller::new(8.0, 0.0, 0.333, 6.0, h_max),
            stiff: Stiffness::new(6.1),
        })
    }

    /// Evaluate the 3 extra stages of the last accepted step and its
    /// interpolation coefficients (Hairer's `rcont`).
    fn prepare_dense<Sys>(&mut self, sys: &Sys, stats: &mut Stats) -> Result<(), SolveError>
    where
        Sys: FirstOrderSystem<Dim = D>,
        DefaultAllocator: Allocator<D, D>,
    {
        let Dop853 {
            t_prev,
            y_prev,
            y,
            h_acc: h,
            k,
            acc,
            extra,
            y_stage,
            cont,
            ..
        } = self;
        let (h, n) = (*h, y.len());
        for m in 0..3 {
            let (done, rest) = extra.split_at_mut(m);
            for i in 0..n {
                let mut s = 0.0;
                for (j, a) in AX[m].iter().enumerate().take(S + 1 + m) {
                    s += a * stage(acc, &k[0], done, j)[i];
                }
                y_stage[i] = y_prev[i] + h * s;
            }
            stats.rhs_evals += 1;
            rhs(sys, *t_prev + CX[m] * h, y_stage, &mut rest[0], stats.steps)?;
        }
        for i in 0..n {
            let ydiff = y[i] - y_prev[i];
            let bspl = h * acc[0][i] - ydiff;
            cont[0][i] = y_prev[i];
            cont[1][i] = ydiff;
            cont[2][i] = bspl;
            cont[3][i] = ydiff - h * k[0][i] - bspl;
            for (r, row) in D.iter().enumerate() {
                let mut s = 0.0;
                for (j, d) in row.iter().enumerate() {
                    s += d * stage(acc, &k[0], extra, j)[i];
                }
                cont[4 + r][i] = h * s;
            }
        }
        Ok(())
    }
}

impl<Sys> Kernel<Sys> for Dop853<Sys::Dim>
where
    Sys: FirstOrderSystem,
    DefaultAllocator: Allocator<Sys::Dim> + Allocator<Sys::Dim, Sys::Dim>,
{
    fn step(&mut self, sys: &Sys, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        stats.rhs_evals += std::mem::take(&mut self.pending_evals);
        let steps = stats.steps;
        let (h, t_new) = trial_step(self.t, self.h, t_limit, steps)?;
        let n = self.y.len();
        {
            let Dop853 {
                t, y, k, y_stage, ..
            } = self;
            for i in 1..S {
                let (done, rest) = k.split_at_mut(i);
                for c in 0..n {
                    let mut s = 0.0;
                    for (j, kj) in done.iter().enumerate() {
                        s += A[i][j] * kj[c];
                    }
                    y_stage[c] = y[c] + h * s;
                }
                stats.rhs_evals += 1;
                rhs(sys, *t + C[i] * h, y_stage, &mut rest[0], steps)?;
            }
        }
        // y1 = y + h sum b_i k_i, and the two error estimates.
        let (mut err5, mut err3) = (0.0, 0.0);
        for c in 0..n {
            let (mut s, mut e5, mut e3) = (0.0, 0.0, 0.0);
            for j in 0..S {
                let kj = self.k[j][c];
                s += B[j] * kj;
                e5 += ER[j] * kj;
                e3 += BHH[j] * kj;
            }
            let y1 = self.y[c] + h * s;
            self.y_new[c] = y1;
            let sk = weight(self.rtol, self.atol, self.y[c], y1);
            err3 += ((s - e3) / sk).powi(2);
            err5 += (e5 / sk).powi(2);
        }
        let err = if n == 0 {
            0.0
        } else {
            let mut deno = err5 + 0.01 * err3;
            if deno <= 0.0 {
                deno = 1.0;
            }
            h * err5 * (1.0 / (n as f64 * deno)).sqrt()
        };
        let (accepted, h_next) = self.ctrl.next(h, err);
        self.h = h_next;
        if !accepted {
            return Ok(false);
        }
        stats.rhs_evals += 1;
        rhs(sys, t_new, &self.y_new, &mut self.f_new, steps)?;
        self.accepted += 1;
        if self.stiff.due(self.accepted) {
            // h |lambda| from the last stage (at c = 1) and f(t + h, y1).
            let stnum = dist2(&self.f_new, &self.k[S - 1]);
            let stden = dist2(&self.y_new, &self.y_stage);
            if self.stiff.test(h, stnum, stden) {
                return Err(SolveError::StiffnessDetected {
                    time: self.t,
                    steps,
                });
            }
        }
        std::mem::swap(&mut self.k, &mut self.acc);
        std::mem::swap(&mut self.k[0], &mut self.f_new);
        std::mem::swap(&mut self.y_prev, &mut self.y);
        std::mem::swap(&mut self.y, &mut self.y_new);
        self.t_prev = self.t;
        self.t = t_new;
        self.h_acc = h;
        self.dense_ready = false;
        Ok(true)
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn y(&self) -> &OVector<f64, Sys::Dim> {
        &self.y
    }

    fn interpolate(
        &mut self,
        sys: &Sys,
        t: f64,
        out: &mut OVector<f64, Sys::Dim>,
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        if self.accepted == 0 {
            out.copy_from(&self.y);
            return Ok(());
        }
        if !self.dense_ready {
            self.prepare_dense(sys, stats)?;
            self.dense_ready = true;
        }
        let s = (t - self.t_prev) / self.h_acc;
        let s1 = 1.0 - s;
        let c = &self.cont;
        for i in 0..out.len() {
            let conpar = c[4][i] + s * (c[5][i] + s1 * (c[6][i] + s * c[7][i]));
            out[i] = c[0][i] + s * (c[1][i] + s1 * (c[2][i] + s * (c[3][i] + s1 * conpar)));
        }
        Ok(())
    }
}
