//! The few NumPy and CPython scalar semantics the classic-control envs depend on, written out so
//! that the Rust arithmetic rounds exactly where Gymnasium's does.
//!
//! * [`Num`]: a scalar that remembers its NumPy dtype. Under NEP 50 (NumPy 2) a Python float is
//!   "weak": `np.float32(x) * 0.0015` casts `0.0015` to float32 and multiplies in float32, while
//!   `np.float32(x) + np.float64(y)` is a float64 sum. Comparisons follow the same rule.
//! * [`libm_pow`]/[`libm_powf`]: `x ** 2` on a NumPy scalar (and `math.pow`) calls the C library's
//!   `pow`, which is not always the correctly rounded `x * x`, so we call it too.
//! * [`np_cos_f32`]/[`np_sin_f32`]: NumPy's own float32 sine and cosine (float64 ones call libm).
//! * [`np_clip`], [`py_remainder`]: `np.clip` with constant bounds and Python's `%`.

use std::cmp::Ordering;
use std::ops::{Add, Mul, Neg, Rem, Sub};

/// A NumPy or Python scalar together with the dtype that decides how arithmetic on it rounds.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Num {
    /// `np.float32`.
    F32(f32),
    /// `np.float64`.
    F64(f64),
    /// A Python `float` (or `int`): weak under NEP 50, it takes the dtype of the NumPy scalar it
    /// meets, and stays a double when it meets another Python number.
    Py(f64),
}

/// The dtype a binary operation computes in.
enum Promoted {
    F32(f32, f32),
    F64(f64, f64),
    Py(f64, f64),
}

impl Num {
    /// The value as a double (exact for every variant).
    pub(crate) fn to_f64(self) -> f64 {
        match self {
            Num::F32(x) => f64::from(x),
            Num::F64(x) | Num::Py(x) => x,
        }
    }

    /// The value as NumPy casts it to float32 (round to nearest even).
    pub(crate) fn to_f32(self) -> f32 {
        match self {
            Num::F32(x) => x,
            Num::F64(x) | Num::Py(x) => x as f32,
        }
    }

    fn promote(self, other: Num) -> Promoted {
        use Num::*;
        match (self, other) {
            (F64(_), _) | (_, F64(_)) => Promoted::F64(self.to_f64(), other.to_f64()),
            (F32(a), F32(b)) => Promoted::F32(a, b),
            // NEP 50: the Python float is cast to float32 first, then the op runs in float32.
            (F32(a), Py(b)) => Promoted::F32(a, b as f32),
            (Py(a), F32(b)) => Promoted::F32(a as f32, b),
            (Py(a), Py(b)) => Promoted::Py(a, b),
        }
    }

    fn binop(self, other: Num, op64: fn(f64, f64) -> f64, op32: fn(f32, f32) -> f32) -> Num {
        match self.promote(other) {
            Promoted::F32(a, b) => Num::F32(op32(a, b)),
            Promoted::F64(a, b) => Num::F64(op64(a, b)),
            Promoted::Py(a, b) => Num::Py(op64(a, b)),
        }
    }

    /// `x ** 2`: NumPy scalars and Python floats both call the C library's `pow`.
    pub(crate) fn squared(self) -> Num {
        match self {
            Num::F32(x) => Num::F32(libm_powf(x, 2.0)),
            Num::F64(x) => Num::F64(libm_pow(x, 2.0)),
            Num::Py(x) => Num::Py(libm_pow(x, 2.0)),
        }
    }
}

impl Add for Num {
    type Output = Num;
    fn add(self, other: Num) -> Num {
        self.binop(other, |a, b| a + b, |a, b| a + b)
    }
}

impl Sub for Num {
    type Output = Num;
    fn sub(self, other: Num) -> Num {
        self.binop(other, |a, b| a - b, |a, b| a - b)
    }
}

impl Mul for Num {
    type Output = Num;
    fn mul(self, other: Num) -> Num {
        self.binop(other, |a, b| a * b, |a, b| a * b)
    }
}

impl Rem for Num {
    type Output = Num;
    fn rem(self, other: Num) -> Num {
        self.binop(other, py_remainder, py_remainder_f32)
    }
}

impl Neg for Num {
    type Output = Num;
    fn neg(self) -> Num {
        match self {
            Num::F32(x) => Num::F32(-x),
            Num::F64(x) => Num::F64(-x),
            Num::Py(x) => Num::Py(-x),
        }
    }
}

impl PartialEq for Num {
    fn eq(&self, other: &Num) -> bool {
        self.partial_cmp(other) == Some(Ordering::Equal)
    }
}

/// Comparisons promote as arithmetic does: `np.float32(0.07) > 0.07` is `False` in NumPy 2,
/// because `0.07` is cast to float32 before comparing.
impl PartialOrd for Num {
    fn partial_cmp(&self, other: &Num) -> Option<Ordering> {
        match self.promote(*other) {
            Promoted::F32(a, b) => a.partial_cmp(&b),
            Promoted::F64(a, b) | Promoted::Py(a, b) => a.partial_cmp(&b),
        }
    }
}

/// Python's builtin `max(a, b)`: `b` only if `b > a`, else `a` (with `a`'s type).
pub(crate) fn py_max(a: Num, b: Num) -> Num {
    if b > a { b } else { a }
}

/// Python's builtin `min(a, b)`: `b` only if `b < a`, else `a` (with `a`'s type).
pub(crate) fn py_min(a: Num, b: Num) -> Num {
    if b < a { b } else { a }
}

/// The C library's `pow`, as CPython's `math.pow`/`float ** x` and NumPy's scalar `**` call it.
///
/// glibc's `pow(x, 2.0)` differs from the correctly rounded `x * x` in about one case in a
/// thousand, so `x * x` would not be bit-exact. The exponent goes through `black_box` so that
/// LLVM cannot rewrite `pow(x, 2.0)` into `x * x`.
#[inline]
pub(crate) fn libm_pow(x: f64, y: f64) -> f64 {
    x.powf(std::hint::black_box(y))
}

/// The C library's `powf`, as NumPy's float32 scalar `**` calls it (see [`libm_pow`]).
#[inline]
pub(crate) fn libm_powf(x: f32, y: f32) -> f32 {
    x.powf(std::hint::black_box(y))
}

/// `np.clip(x, lo, hi)` with constant, non-NaN bounds: NumPy's loop is
/// `if x < lo { x = lo }; if x > hi { x = hi }`, so NaN passes through.
#[inline]
pub(crate) fn np_clip(mut x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        x = lo;
    }
    if x > hi {
        x = hi;
    }
    x
}

/// [`np_clip`] for float32 arrays.
#[inline]
pub(crate) fn np_clip_f32(mut x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        x = lo;
    }
    if x > hi {
        x = hi;
    }
    x
}

/// `a % b` for floats, as CPython's `float_rem` and NumPy's `npy_remainder`: `fmod`, moved into
/// `b`'s sign, and a zero result takes `b`'s sign.
pub(crate) fn py_remainder(a: f64, b: f64) -> f64 {
    if b == 0.0 {
        return a % b;
    }
    let m = a % b; // Rust's `%` is C's fmod (exact).
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) { m + b } else { m }
    } else {
        0.0f64.copysign(b)
    }
}

fn py_remainder_f32(a: f32, b: f32) -> f32 {
    if b == 0.0 {
        return a % b;
    }
    let m = a % b;
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) { m + b } else { m }
    } else {
        0.0f32.copysign(b)
    }
}

/// `np.sin`: NumPy 2 calls libm for float64 sine and cosine (as `math.sin` does), and its own
/// SIMD code for float32 ([`np_sin_f32`]).
pub(crate) fn np_sin(x: Num) -> Num {
    match x {
        Num::F32(x) => Num::F32(np_sin_f32(x)),
        Num::F64(x) | Num::Py(x) => Num::F64(x.sin()),
    }
}

/// `np.cos` of a float32: NumPy's SIMD algorithm (`loops_trigonometric.dispatch.cpp`), which is
/// not libm's `cosf` and not `(x as f64).cos() as f32` (about 16% of results differ by an ulp).
pub(crate) fn np_cos_f32(x: f32) -> f32 {
    np_sincos_f32(x, true)
}

/// `np.sin` of a float32, see [`np_cos_f32`].
pub(crate) fn np_sin_f32(x: f32) -> f32 {
    np_sincos_f32(x, false)
}

/// NumPy 2's float32 sine/cosine on CPUs with FMA (x86-64 with AVX2 or AVX-512, aarch64):
/// Cody–Waite range reduction by π/2 in three fused steps, a minimax polynomial on [-π/4, π/4]
/// chosen by quadrant, and libm's `sinf`/`cosf` beyond the reduction's range. The source's
/// `MulAdd`s are fused, reproduced with `mul_add` (a single rounding on every platform).
fn np_sincos_f32(x: f32, cos: bool) -> f32 {
    if x.is_nan() {
        return f32::NAN;
    }
    // NumPy's literals (both exact or rounding to the intended float32).
    #[allow(clippy::excessive_precision)]
    let max_cody = if cos { 71476.0625f32 } else { 117435.992f32 };
    if x.abs() > max_cody {
        return if cos { x.cos() } else { x.sin() };
    }
    let two_over_pi = f32::from_bits(0x3f22_f983); // 0x1.45f306p-1
    let pio2_high = f32::from_bits(0xbfc9_0fd8); // -0x1.921fb0p+00
    let pio2_med = f32::from_bits(0xb4a8_885a); // -0x1.5110b4p-22
    let pio2_low = f32::from_bits(0xa7c2_34c4); // -0x1.846988p-48
    let rint_magic = f32::from_bits(0x4b40_0000); // 0x1.8p+23

    // Round x * 2/pi to the nearest integer by adding and subtracting 1.5 * 2^23. The source
    // writes a separate `Mul` and `Add`, but the compiler contracts them into one FMA in NumPy's
    // wheels: with two roundings, results differ from `np.cos` next to odd multiples of pi/4.
    let quadrant = x.mul_add(two_over_pi, rint_magic) - rint_magic;
    let mut r = quadrant.mul_add(pio2_high, x);
    r = quadrant.mul_add(pio2_med, r);
    r = quadrant.mul_add(pio2_low, r);
    let r2 = r * r;

    let mut c = f32::from_bits(0x37cc_730b).mul_add(r2, f32::from_bits(0xbab6_036e));
    c = c.mul_add(r2, f32::from_bits(0x3d2a_aa9e));
    c = c.mul_add(r2, -0.5);
    c = c.mul_add(r2, 1.0);

    let mut s = f32::from_bits(0x363e_9dde).mul_add(r2, f32::from_bits(0xb950_35dd));
    s = s.mul_add(r2, f32::from_bits(0x3c08_88cd));
    s = s.mul_add(r2, f32::from_bits(0xbe2a_aaab));
    s = s.mul_add(r2, 0.0);
    s = s.mul_add(r, r);

    // |quadrant| <= 2^17 here, so the conversion is exact.
    let mut q = quadrant as i32;
    if cos {
        q += 1;
    }
    let v = if q & 1 == 0 { s } else { c };
    // NumPy negates by `0 - v` (a masked subtraction), which turns -0.0 into +0.0.
    if q & 2 == 2 { 0.0 - v } else { v }
}

/// Uniform draw on `[low, high)` as NumPy's `Generator.uniform`: `low + (high - low) * u` with
/// `u` a 53-bit double in `[0, 1)` (the generator differs from NumPy's, the distribution not).
pub(crate) fn uniform(rng: &mut crate::EnvRng, low: f64, high: f64) -> f64 {
    use rand::Rng;
    low + (high - low) * rng.random::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NumPy's float32 sin/cos, recorded by `tools/record_gymnasium_fixtures.py`.
    #[test]
    fn float32_trig_matches_numpy() {
        let text = include_str!("../../tests/fixtures/numpy_float32_trig.json");
        let v: serde_json::Value = serde_json::from_str(text).expect("fixture parses");
        let get = |k: &str| -> Vec<f32> {
            v[k].as_array()
                .expect("array")
                .iter()
                .map(|b| f32::from_bits(b.as_u64().expect("bit pattern") as u32))
                .collect()
        };
        let (x, cos, sin) = (get("x_bits"), get("cos_bits"), get("sin_bits"));
        assert!(x.len() > 1000);
        let mut bad = 0;
        for i in 0..x.len() {
            let (c, s) = (np_cos_f32(x[i]), np_sin_f32(x[i]));
            if c.to_bits() != cos[i].to_bits() || s.to_bits() != sin[i].to_bits() {
                if bad < 10 {
                    eprintln!(
                        "x={:e} ({:#x}): cos numpy {:e} got {:e}; sin numpy {:e} got {:e}",
                        x[i],
                        x[i].to_bits(),
                        cos[i],
                        c,
                        sin[i],
                        s
                    );
                }
                bad += 1;
            }
        }
        assert_eq!(
            bad,
            0,
            "{bad} of {} float32 sin/cos differ from NumPy",
            x.len()
        );
    }

    #[test]
    fn weak_python_floats() {
        // np.float32(0.07) > 0.07 is False under NEP 50; as doubles it would be True.
        assert!(Num::F32(0.07) <= Num::Py(0.07));
        assert!(Num::F32(0.07).to_f64() > 0.07);
        // np.float32 + np.float64 is a float64 sum.
        assert!(matches!(Num::F32(1.0) + Num::F64(1e-10), Num::F64(_)));
        assert!(matches!(Num::F32(1.0) + Num::Py(1e-10), Num::F32(x) if x == 1.0));
        assert_eq!(py_remainder(-1.0, 3.0), 2.0);
        assert_eq!(py_remainder(1.0, -3.0), -2.0);
        assert_eq!(py_remainder(-3.0, 3.0).to_bits(), 0.0f64.to_bits());
    }
}
