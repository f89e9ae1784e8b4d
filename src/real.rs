//! Numbers that are one value or four: the physics and the predictive law are written once
//! over [`Real`], run on `f64` by the simulator and the daemon, and on [`Lanes`] (four
//! episodes side by side in SIMD registers) by the tuner.
//!
//! Every operation gives the same bits on `f64` as on each lane of [`Lanes`], so an
//! episode run four at a time is the episode run alone: `+ - * /` and `sqrt` are IEEE
//! operations in both, and everything else (`exp`, `ln`, `sin_cos`, `atan2`, `min`, `max`,
//! rounding) runs on `f64` as lane 0 of the same SIMD code. Branches on values are written
//! as selects ([`Real::select`]), so no lane's result depends on another lane's.
use std::fmt::Debug;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

use wide::{f64x4, CmpEq, CmpGe, CmpGt, CmpLe, CmpLt};

/// The most lanes a [`Real`] may have.
pub const MAX_LANES: usize = 32;

/// Four `f64` lanes, one episode each.
pub type Lanes = f64x4;

/// 2^1000, exactly.
const TWO_TO_1000: f64 = 1.071_508_607_186_267_3e301;

/// exp beyond wide's range, lane by lane.
trait ExpLarge {
    fn exp_large(self) -> Self;
}

impl ExpLarge for f64x4 {
    /// `exp` for x in (708, 709.8]: e^(x/2) squared, which overflows only where the true
    /// value does.
    fn exp_large(self) -> Self {
        let half = f64x4::exp(self * f64x4::splat(0.5));
        half * half
    }
}

/// Degrees per radian, as `f64::to_degrees` has it.
const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;
/// Radians per degree, as `f64::to_radians` has it.
const RAD_PER_DEG: f64 = std::f64::consts::PI / 180.0;

/// A lane-wise boolean: `bool` for `f64`, a SIMD mask for [`Lanes`].
pub trait Mask:
    Copy + Debug + BitAnd<Output = Self> + BitOr<Output = Self> + Not<Output = Self>
{
    /// True when any lane is set.
    fn any(self) -> bool;
    /// True when every lane is set.
    fn all(self) -> bool;
    /// Lane `i` (0 for `bool`).
    fn lane(self, i: usize) -> bool;
}

impl Mask for bool {
    #[inline(always)]
    fn any(self) -> bool {
        self
    }
    #[inline(always)]
    fn all(self) -> bool {
        self
    }
    #[inline(always)]
    fn lane(self, _: usize) -> bool {
        self
    }
}

/// A mask of [`Lanes`]: all ones or all zeros per lane.
#[derive(Debug, Clone, Copy)]
pub struct LaneMask(f64x4);

impl BitAnd for LaneMask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        LaneMask(self.0 & o.0)
    }
}
impl BitOr for LaneMask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        LaneMask(self.0 | o.0)
    }
}
impl Not for LaneMask {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        LaneMask(!self.0)
    }
}
impl Mask for LaneMask {
    #[inline(always)]
    fn any(self) -> bool {
        self.0.any()
    }
    #[inline(always)]
    fn all(self) -> bool {
        self.0.all()
    }
    #[inline(always)]
    fn lane(self, i: usize) -> bool {
        self.0.as_array_ref()[i].to_bits() != 0
    }
}

/// What the physics and the laws need of a number.
pub trait Real:
    Copy
    + Debug
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    type Mask: Mask;
    /// How many values this is (at most [`MAX_LANES`]).
    const LANES: usize;

    fn splat(v: f64) -> Self;
    /// Lane `i` from `f(i)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// Lane `i` (0 for `f64`).
    fn lane(self, i: usize) -> f64;

    fn lt(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn gt(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn eq(self, o: Self) -> Self::Mask;
    fn is_nan(self) -> Self::Mask;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> Self::Mask {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
    /// `a` where `m` is set, `b` elsewhere.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;

    fn abs(self) -> Self;
    fn sqrt(self) -> Self;
    fn floor(self) -> Self;
    /// Round half to even.
    fn round_ties_even(self) -> Self;
    /// The lesser, or the other when one is NaN.
    fn min(self, o: Self) -> Self;
    /// The greater, or the other when one is NaN.
    fn max(self, o: Self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sin_cos(self) -> (Self, Self);
    /// `atan2(self, x)`.
    fn atan2(self, x: Self) -> Self;
    /// The magnitude of `self` with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self;

    /// `self.max(lo).min(hi)`, as `f64::clamp` for lo <= hi and no NaN.
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        self.max(lo).min(hi)
    }
    #[inline(always)]
    fn to_radians(self) -> Self {
        self * Self::splat(RAD_PER_DEG)
    }
    #[inline(always)]
    fn to_degrees(self) -> Self {
        self * Self::splat(DEG_PER_RAD)
    }
    /// -1, 0 (for 0 and NaN) or 1... as `f64::signum` but 0 at 0: only for nonzero use.
    #[inline(always)]
    fn signum(self) -> Self {
        Self::splat(1.0).copysign(self)
    }
    /// An angle in degrees brought into [0, 360) (`rem_euclid`, lane by lane, where needed).
    #[inline(always)]
    fn wrap_degrees(self) -> Self {
        let inside = self.ge(Self::splat(0.0)) & self.lt(Self::splat(360.0));
        if inside.all() {
            self
        } else {
            Self::select(
                inside,
                self,
                Self::from_fn(|i| self.lane(i).rem_euclid(360.0)),
            )
        }
    }
    /// tanh, exactly odd: below 0.625 in magnitude a rational function (Cephes' tanh, one
    /// division and no `exp`: the rover's yaw target stays there), above it through one
    /// `exp`; beyond 19, +-1.
    #[inline(always)]
    fn tanh(self) -> Self {
        let c = Self::splat;
        let a = self.abs();
        let z = a * a;
        let p = (c(-9.643_991_794_250_523e-1) * z + c(-9.928_772_310_019_186e1)) * z
            + c(-1.614_687_684_417_084_5e3);
        let q = ((z + c(1.128_116_784_916_329_3e2)) * z + c(2.235_488_390_601_006e3)) * z
            + c(4.844_063_053_251_255e3);
        let small = a + a * (z * p / q);
        let near = a.lt(c(0.625));
        let t = if near.all() {
            small
        } else {
            let e = (a + a).exp();
            let big = c(1.0) - c(2.0) / (e + c(1.0));
            Self::select(near, small, Self::select(a.gt(c(19.0)), c(1.0), big))
        };
        t.copysign(self)
    }
    /// `x^e` for x in (0, 1] through `ln` and `exp`.
    #[inline(always)]
    fn pow(self, e: Self) -> Self {
        (e * self.ln()).exp()
    }
}

impl Real for f64x4 {
    type Mask = LaneMask;
    const LANES: usize = 4;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        f64x4::splat(v)
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f64x4::new([f(0), f(1), f(2), f(3)])
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.as_array_ref()[i]
    }
    #[inline(always)]
    fn lt(self, o: Self) -> LaneMask {
        LaneMask(self.cmp_lt(o))
    }
    #[inline(always)]
    fn le(self, o: Self) -> LaneMask {
        LaneMask(self.cmp_le(o))
    }
    #[inline(always)]
    fn gt(self, o: Self) -> LaneMask {
        LaneMask(self.cmp_gt(o))
    }
    #[inline(always)]
    fn ge(self, o: Self) -> LaneMask {
        LaneMask(self.cmp_ge(o))
    }
    #[inline(always)]
    fn eq(self, o: Self) -> LaneMask {
        LaneMask(self.cmp_eq(o))
    }
    #[inline(always)]
    fn is_nan(self) -> LaneMask {
        LaneMask(f64x4::is_nan(self))
    }
    #[inline(always)]
    fn select(m: LaneMask, a: Self, b: Self) -> Self {
        m.0.blend(a, b)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64x4::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64x4::sqrt(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f64x4::floor(self)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        f64x4::round(self)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        f64x4::min(self, o)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64x4::max(self, o)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        // wide's exp gives 0 beyond +-708.4 and for NaN: overflow is infinite, NaN stays
        // NaN (below -708.4 the true value is subnormal; 0 is kept).
        let e = f64x4::exp(self);
        let e = self.cmp_gt(f64x4::splat(708.0)).blend(self.exp_large(), e);
        // ln(f64::MAX) = 709.78...
        let e = self
            .cmp_gt(f64x4::splat(709.8))
            .blend(f64x4::splat(f64::INFINITY), e);
        self.is_nan().blend(self, e)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        // Good to about 1e-13, relative: all the power curve needs (a Newton step on
        // exp(y) = x would make it a few ulp, for 7 % of an episode). wide's ln is only
        // right from 1.2e-38 (f32's smallest normal) up: smaller values are scaled by
        // 2^1000 first (within 1e-12 there); 0 gives -inf, a negative number or NaN gives NaN, inf gives inf.
        let tiny = self.cmp_lt(f64x4::splat(1e-30));
        let scaled = tiny.blend(self * f64x4::splat(TWO_TO_1000), self);
        let l = f64x4::ln(scaled);
        let l = tiny.blend(l - f64x4::splat(1000.0 * std::f64::consts::LN_2), l);
        let l = self
            .cmp_eq(f64x4::ZERO)
            .blend(f64x4::splat(f64::NEG_INFINITY), l);
        let l = self
            .cmp_eq(f64x4::splat(f64::INFINITY))
            .blend(f64x4::splat(f64::INFINITY), l);
        (self.cmp_lt(f64x4::ZERO) | self.is_nan()).blend(f64x4::splat(f64::NAN), l)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64x4::sin_cos(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64x4::atan2(self, x)
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        f64x4::copysign(self, sign)
    }
}

/// Lane 0 of the SIMD operation on `v` splat.
#[inline(always)]
fn via(v: f64, op: impl Fn(f64x4) -> f64x4) -> f64 {
    op(f64x4::splat(v)).as_array_ref()[0]
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, _: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn eq(self, o: Self) -> bool {
        self == o
    }
    #[inline(always)]
    fn is_nan(self) -> bool {
        f64::is_nan(self)
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f64::floor(self)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        via(self, f64x4::round)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        f64x4::min(f64x4::splat(self), f64x4::splat(o)).as_array_ref()[0]
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64x4::max(f64x4::splat(self), f64x4::splat(o)).as_array_ref()[0]
    }
    #[inline(always)]
    fn exp(self) -> Self {
        via(self, <f64x4 as Real>::exp)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        via(self, <f64x4 as Real>::ln)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = f64x4::splat(self).sin_cos();
        (s.as_array_ref()[0], c.as_array_ref()[0])
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64x4::atan2(f64x4::splat(self), f64x4::splat(x)).as_array_ref()[0]
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        f64::copysign(self, sign)
    }
}

/// 4 N lanes as N [`Lanes`]: N independent instruction streams, which the physics' long
/// chains of dependent operations (an `exp` feeds a division feeds the next step) need to
/// keep the SIMD units busy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wide<const N: usize>([f64x4; N]);

/// A mask of [`Wide`].
#[derive(Debug, Clone, Copy)]
pub struct WideMask<const N: usize>([LaneMask; N]);

impl<const N: usize> BitAnd for WideMask<N> {
    type Output = Self;
    #[inline(always)]
    fn bitand(mut self, o: Self) -> Self {
        for k in 0..N {
            self.0[k] = self.0[k] & o.0[k];
        }
        self
    }
}
impl<const N: usize> BitOr for WideMask<N> {
    type Output = Self;
    #[inline(always)]
    fn bitor(mut self, o: Self) -> Self {
        for k in 0..N {
            self.0[k] = self.0[k] | o.0[k];
        }
        self
    }
}
impl<const N: usize> Not for WideMask<N> {
    type Output = Self;
    #[inline(always)]
    fn not(mut self) -> Self {
        for k in 0..N {
            self.0[k] = !self.0[k];
        }
        self
    }
}
impl<const N: usize> Mask for WideMask<N> {
    #[inline(always)]
    fn any(self) -> bool {
        self.0.iter().any(|m| m.any())
    }
    #[inline(always)]
    fn all(self) -> bool {
        self.0.iter().all(|m| m.all())
    }
    #[inline(always)]
    fn lane(self, i: usize) -> bool {
        self.0[i / 4].lane(i % 4)
    }
}

macro_rules! wide_binop {
    ($tr:ident, $f:ident, $atr:ident, $af:ident, $op:tt, $aop:tt) => {
        impl<const N: usize> $tr for Wide<N> {
            type Output = Self;
            #[inline(always)]
            fn $f(mut self, o: Self) -> Self {
                for k in 0..N {
                    self.0[k] $aop o.0[k];
                }
                self
            }
        }
        impl<const N: usize> $atr for Wide<N> {
            #[inline(always)]
            fn $af(&mut self, o: Self) {
                *self = *self $op o;
            }
        }
    };
}
wide_binop!(Add, add, AddAssign, add_assign, +, +=);
wide_binop!(Sub, sub, SubAssign, sub_assign, -, -=);
wide_binop!(Mul, mul, MulAssign, mul_assign, *, *=);
impl<const N: usize> Div for Wide<N> {
    type Output = Self;
    #[inline(always)]
    fn div(mut self, o: Self) -> Self {
        for k in 0..N {
            self.0[k] /= o.0[k];
        }
        self
    }
}
impl<const N: usize> Neg for Wide<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        for k in 0..N {
            self.0[k] = -self.0[k];
        }
        self
    }
}

macro_rules! wide_unary {
    ($($f:ident),*) => {
        $(#[inline(always)] fn $f(mut self) -> Self {
            for k in 0..N {
                self.0[k] = Real::$f(self.0[k]);
            }
            self
        })*
    };
}
macro_rules! wide_binary {
    ($($f:ident),*) => {
        $(#[inline(always)] fn $f(mut self, o: Self) -> Self {
            for k in 0..N {
                self.0[k] = Real::$f(self.0[k], o.0[k]);
            }
            self
        })*
    };
}
macro_rules! wide_cmp {
    ($($f:ident),*) => {
        $(#[inline(always)] fn $f(self, o: Self) -> WideMask<N> {
            let mut m = WideMask([LaneMask(f64x4::ZERO); N]);
            for k in 0..N {
                m.0[k] = Real::$f(self.0[k], o.0[k]);
            }
            m
        })*
    };
}

impl<const N: usize> Real for Wide<N> {
    type Mask = WideMask<N>;
    const LANES: usize = 4 * N;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Wide([f64x4::splat(v); N])
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut v = Self::splat(0.0);
        for k in 0..N {
            v.0[k] = Real::from_fn(|i| f(4 * k + i));
        }
        v
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i / 4].lane(i % 4)
    }
    wide_cmp!(lt, le, gt, ge, eq);
    #[inline(always)]
    fn is_nan(self) -> WideMask<N> {
        let mut m = WideMask([LaneMask(f64x4::ZERO); N]);
        for k in 0..N {
            m.0[k] = Real::is_nan(self.0[k]);
        }
        m
    }
    #[inline(always)]
    fn select(m: WideMask<N>, a: Self, b: Self) -> Self {
        Wide(std::array::from_fn(|k| {
            Real::select(m.0[k], a.0[k], b.0[k])
        }))
    }
    wide_unary!(abs, sqrt, floor, round_ties_even, exp, ln);
    wide_binary!(min, max, atan2, copysign);
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (mut s, mut c) = (self, self);
        for k in 0..N {
            (s.0[k], c.0[k]) = Real::sin_cos(self.0[k]);
        }
        (s, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every operation on four lanes gives, lane by lane, the bits it gives on one `f64`.
    #[test]
    fn lanes_agree_with_scalars_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let specials = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            19.5,
            -19.5,
            1e-300,
            359.999,
            360.0,
            2.5,
            708.5,
            750.0,
            -750.0,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for k in 0..20_000 {
            let pick = |rng: &mut ChaCha8Rng| {
                if k % 10 == 0 {
                    specials[rng.gen_range(0..specials.len())]
                } else {
                    rng.gen_range(-400.0..400.0) * 10f64.powi(rng.gen_range(-3..2))
                }
            };
            let a: [f64; 4] = std::array::from_fn(|_| pick(&mut rng));
            let b: [f64; 4] = std::array::from_fn(|_| pick(&mut rng));
            let (la, lb) = (Lanes::from_fn(|i| a[i]), Lanes::from_fn(|i| b[i]));
            type Op = (&'static str, fn(f64, f64) -> f64, fn(Lanes, Lanes) -> Lanes);
            let ops: [Op; 14] = [
                ("exp", |x, _| Real::exp(x), |x, _| Real::exp(x)),
                (
                    "ln",
                    |x, _| Real::ln(x.abs()),
                    |x, _| Real::ln(Real::abs(x)),
                ),
                ("sin", |x, _| Real::sin_cos(x).0, |x, _| Real::sin_cos(x).0),
                ("cos", |x, _| Real::sin_cos(x).1, |x, _| Real::sin_cos(x).1),
                ("atan2", Real::atan2, Real::atan2),
                ("tanh", |x, _| Real::tanh(x), |x, _| Real::tanh(x)),
                (
                    "pow",
                    |x, y| Real::pow(x.abs(), y),
                    |x, y| Real::pow(Real::abs(x), y),
                ),
                ("min", Real::min, Real::min),
                ("max", Real::max, Real::max),
                (
                    "clamp",
                    |x, y| Real::clamp(x, -y.abs(), y.abs()),
                    |x, y| Real::clamp(x, -Real::abs(y), Real::abs(y)),
                ),
                (
                    "round",
                    |x, _| Real::round_ties_even(x),
                    |x, _| Real::round_ties_even(x),
                ),
                (
                    "sqrt",
                    |x, _| Real::sqrt(x.abs()),
                    |x, _| Real::sqrt(Real::abs(x)),
                ),
                (
                    "select",
                    |x, y| f64::select(x.lt(y), x, y),
                    |x, y| Lanes::select(x.lt(y), x, y),
                ),
                ("copysign", Real::copysign, Real::copysign),
            ];
            // And on Wide<2>, whose lanes 4..8 are a second f64x4.
            let (wa, wb) = (
                Wide::<2>::from_fn(|i| a[i % 4]),
                Wide::<2>::from_fn(|i| b[(i + 1) % 4]),
            );
            let wide = Real::tanh(wa) * Real::exp(Real::min(wb, Wide::<2>::splat(5.0)))
                + Wide::<2>::select(wa.lt(wb), wa, wb);
            for i in 0..8 {
                let (x, y) = (a[i % 4], b[(i + 1) % 4]);
                let want = Real::tanh(x) * Real::exp(Real::min(y, 5.0)) + f64::select(x < y, x, y);
                let got = wide.lane(i);
                assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "Wide<2> lane {i}: {got} vs {want}"
                );
            }
            for (name, one, four) in ops {
                let got = four(la, lb);
                for i in 0..4 {
                    let want = one(a[i], b[i]);
                    assert!(
                        got.lane(i).to_bits() == want.to_bits()
                            || (got.lane(i).is_nan() && want.is_nan()),
                        "{name}({}, {}): lane {} vs scalar {}",
                        a[i],
                        b[i],
                        got.lane(i),
                        want
                    );
                }
            }
        }
    }

    /// The SIMD functions are as accurate as the model needs: a few ulp of the library's,
    /// `ln` within about 1e-13 (only the power curve uses it, through `pow`).
    #[test]
    fn functions_are_close_to_the_library() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..20_000 {
            let x: f64 = rng.gen_range(-20.0..20.0);
            let y: f64 = rng.gen_range(-20.0..20.0);
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
            assert!(
                rel(Real::exp(x), x.exp()) < 2e-15,
                "exp {x}: {}",
                Real::exp(x)
            );
            let l = x.abs().ln();
            assert!(
                (Real::ln(x.abs()) - l).abs() < 2e-13 * l.abs().max(1.0),
                "ln {x}: {} vs {l}",
                Real::ln(x.abs())
            );
            assert!((Real::tanh(x) - x.tanh()).abs() < 2e-15, "tanh {x}");
            let (s, c) = Real::sin_cos(x);
            assert!(
                (s - x.sin()).abs() < 2e-15 && (c - x.cos()).abs() < 2e-15,
                "sin_cos {x}"
            );
            assert!(
                (Real::atan2(x, y) - x.atan2(y)).abs() < 2e-15,
                "atan2 {x} {y}"
            );
        }
        // The edges: overflow, underflow, zero, tiny and huge numbers, NaN.
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        for x in [-700.0, -300.0, 300.0, 700.0, 708.3, 708.5, 709.0, 709.7] {
            assert!(
                rel(Real::exp(x), x.exp()) < 1e-14,
                "exp {x}: {}",
                Real::exp(x)
            );
        }
        assert_eq!(Real::exp(709.9f64), f64::INFINITY);
        assert_eq!(Real::exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(Real::exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(Real::exp(-800.0f64), 0.0);
        assert!(Real::exp(f64::NAN).is_nan());
        for x in [
            5e-324,
            1e-310,
            2.3e-308,
            1e-200,
            1e-40,
            1e-31,
            1e-29,
            1e100,
            f64::MAX,
        ] {
            let l = x.ln();
            // Scaled by 2^1000 below 1e-30: within 1e-12 there.
            let tol = if x < 1e-30 { 1e-12 } else { 2e-13 };
            assert!(
                (Real::ln(x) - l).abs() < tol * l.abs(),
                "ln {x:e}: {}",
                Real::ln(x)
            );
        }
        assert_eq!(Real::ln(0.0f64), f64::NEG_INFINITY);
        assert_eq!(Real::ln(f64::INFINITY), f64::INFINITY);
        assert!(Real::ln(-1.0f64).is_nan() && Real::ln(f64::NAN).is_nan());
        assert!(Real::tanh(f64::NAN).is_nan());
        assert_eq!(Real::tanh(f64::INFINITY), 1.0);
        assert_eq!(Real::tanh(-1e300f64), -1.0);
        assert!(
            (Real::pow(1e-310f64, 0.3653) - 1e-310f64.powf(0.3653)).abs()
                < 1e-12 * 1e-310f64.powf(0.3653)
        );
        assert_eq!(Real::tanh(-0.0f64).to_bits(), (-0.0f64).to_bits());
        assert_eq!(Real::tanh(30.0f64), 1.0);
        assert_eq!(Real::round_ties_even(2.5f64), 2.0);
        assert_eq!(Real::round_ties_even(-3.5f64), -4.0);
    }
}
