//! Safe wrappers around the `gemm` crate's f32/f64 GEMM (runtime-dispatched AVX2 /
//! AVX-512 kernels, single-threaded unless asked: callers parallelise with rayon)
//! on bounds-checked strided views, and the split across the rayon pool used when
//! one product is big and the batch is small.
//!
//! Every product here is `C ← A·B + beta·C`; with `beta == 0` the old `C` is not
//! read (it may hold anything, NaN included).

/// An element type of the products: `f32` or `f64`.
pub trait Element:
    Copy + PartialEq + std::ops::Mul<Output = Self> + Send + Sync + 'static + private::Sealed
{
    /// `0`.
    const ZERO: Self;
    /// `1`.
    const ONE: Self;
}

impl Element for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
}

impl Element for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
}

mod private {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// The largest index a `rows × cols` view with strides `(rs, cs)` touches, plus one
/// (0 for an empty view).
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

/// A borrowed strided `rows × cols` view: entry `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub struct View<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a, T> View<'a, T> {
    /// A view with explicit strides.
    ///
    /// # Panics
    /// If an entry of the view lies outside `data`.
    pub fn strided(data: &'a [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "gemm view out of bounds"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// A row-major `rows × cols` view of the start of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// The transpose of a row-major `rows × cols` matrix, seen as `cols × rows`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn transposed(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, cols, rows, 1, cols)
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// A mutable strided `rows × cols` view: entry `(i, j)` is `data[i * rs + j * cs]`.
/// The strides must not make two entries alias (row-major and column-major
/// blocks of a larger matrix are the use).
#[derive(Debug)]
pub struct ViewMut<'a, T> {
    data: &'a mut [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a, T> ViewMut<'a, T> {
    /// A mutable view with explicit strides.
    ///
    /// # Panics
    /// If an entry lies outside `data`, or two entries alias (neither stride
    /// reaches past the other's whole extent).
    pub fn strided(data: &'a mut [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "gemm view out of bounds"
        );
        assert!(
            rows <= 1 || cols <= 1 || rs >= cols * cs || cs >= rows * rs,
            "gemm output view aliases itself"
        );
        assert!(
            (rows <= 1 || rs > 0) && (cols <= 1 || cs > 0),
            "gemm output view aliases itself"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// A row-major `rows × cols` view of the start of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }
}

/// `C ← A·B + beta·C` with `C` row-major `m × n` (`c.len() == m * n`), on the
/// calling thread.
///
/// # Panics
/// If the dimensions disagree.
pub fn gemm<T: Element>(a: View<'_, T>, b: View<'_, T>, beta: T, c: &mut [T]) {
    let (m, n) = (a.rows, b.cols);
    assert_eq!(c.len(), m * n, "gemm: output size");
    gemm_strided(a, b, beta, ViewMut::row_major(c, m, n), Parallelism::None);
}

/// Multiply-adds below which a product is not worth splitting across threads.
const PAR_MIN_FMA: usize = 1 << 21;

/// As [`gemm`], but lets the `gemm` crate split the product across the current
/// rayon pool when `parallel` is set and the product is big enough to pay for it
/// (it splits along the output columns too, which is what helps a small batch:
/// each thread then streams only part of the weight matrix).
pub fn gemm_par<T: Element>(a: View<'_, T>, b: View<'_, T>, beta: T, c: &mut [T], parallel: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let threads = rayon::current_num_threads();
    if !parallel || threads < 2 || m * k * n < PAR_MIN_FMA {
        gemm(a, b, beta, c);
    } else {
        assert_eq!(c.len(), m * n, "gemm: output size");
        gemm_strided(
            a,
            b,
            beta,
            ViewMut::row_major(c, m, n),
            Parallelism::Rayon(threads),
        );
    }
}

/// How one product runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parallelism {
    /// On the calling thread.
    None,
    /// Split across this many threads of the current rayon pool.
    Rayon(usize),
}

/// `C ← A·B + beta·C` on strided views (`A` is `m × k`, `B` `k × n`, `C` `m × n`).
///
/// # Panics
/// If the dimensions disagree.
pub fn gemm_strided<T: Element>(
    a: View<'_, T>,
    b: View<'_, T>,
    beta: T,
    c: ViewMut<'_, T>,
    par: Parallelism,
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "gemm: inner dimensions");
    assert_eq!((c.rows, c.cols), (m, n), "gemm: output dimensions");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for i in 0..m {
            for j in 0..n {
                let x = &mut c.data[i * c.rs + j * c.cs];
                *x = if beta == T::ZERO { T::ZERO } else { *x * beta };
            }
        }
        return;
    }
    let par = match par {
        Parallelism::None => ::gemm::Parallelism::None,
        Parallelism::Rayon(t) => ::gemm::Parallelism::Rayon(t),
    };
    // SAFETY: the views were bounds-checked when they were made (every index
    // i*rs + j*cs with i < rows, j < cols lies inside the slice), and C's entries
    // do not alias each other; C is exclusively borrowed, so distinct from A and B.
    // gemm computes dst ← alpha·dst + beta·lhs·rhs (dst read only when read_dst).
    unsafe {
        ::gemm::gemm(
            m,
            n,
            k,
            c.data.as_mut_ptr(),
            c.cs as isize,
            c.rs as isize,
            beta != T::ZERO,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            beta,
            T::ONE,
            false,
            false,
            false,
            par,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: View<'_, f64>, b: View<'_, f64>) -> Vec<f64> {
        let mut c = vec![0.0; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                let mut s = 0.0;
                for l in 0..a.cols {
                    s += a.data[i * a.rs + l * a.cs] * b.data[l * b.rs + j * b.cs];
                }
                c[i * b.cols + j] = s;
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_with_transposes_and_split() {
        let (m, k, n) = (300, 130, 70);
        let a: Vec<f64> = (0..m * k)
            .map(|i| ((i * 37 % 101) as f64 - 50.0) / 17.0)
            .collect();
        let b: Vec<f64> = (0..k * n)
            .map(|i| ((i * 53 % 89) as f64 - 44.0) / 13.0)
            .collect();
        let av = View::row_major(&a, m, k);
        let bt = View::transposed(&b, n, k); // b seen as n×k row-major, transposed: k×n
        let want = naive(av, bt);
        let mut c = vec![0.0; m * n];
        gemm(av, bt, 0.0, &mut c);
        let mut c2 = vec![1.0; m * n];
        gemm_par(av, bt, 0.0, &mut c2, true);
        for ((x, y), w) in c.iter().zip(&c2).zip(&want) {
            assert!((x - w).abs() < 1e-10 && (y - w).abs() < 1e-10);
        }
        // beta = 1 accumulates
        let mut c3 = vec![2.0; m * n];
        gemm(av, bt, 1.0, &mut c3);
        assert!(c3
            .iter()
            .zip(&want)
            .all(|(x, w)| (x - w - 2.0).abs() < 1e-10));
    }

    /// A strided output block of a larger matrix gets `A·B` added, the rest is
    /// untouched; `f32` agrees with the naive product; `k = 0` scales by beta.
    #[test]
    fn strided_block_f32_and_empty_inner() {
        let (m, k, n, ld) = (5, 7, 4, 9);
        let a: Vec<f64> = (0..m * k).map(|i| (i % 11) as f64 - 5.0).collect();
        let b: Vec<f64> = (0..k * n).map(|i| (i % 7) as f64 * 0.5).collect();
        let want = naive(View::row_major(&a, m, k), View::row_major(&b, k, n));
        let mut big = vec![1.0f64; (m + 1) * ld];
        let off = ld + 2;
        gemm_strided(
            View::row_major(&a, m, k),
            View::row_major(&b, k, n),
            1.0,
            ViewMut::strided(&mut big[off..], m, n, ld, 1),
            Parallelism::None,
        );
        for (idx, &v) in big.iter().enumerate() {
            let (r, col) = (idx / ld, idx % ld);
            let inside = (1..=m).contains(&r) && (2..2 + n).contains(&col);
            let w = if inside {
                1.0 + want[(r - 1) * n + col - 2]
            } else {
                1.0
            };
            assert_eq!(v, w, "entry {idx}");
        }
        let a32: Vec<f32> = a.iter().map(|&x| x as f32).collect();
        let b32: Vec<f32> = b.iter().map(|&x| x as f32).collect();
        let mut c32 = vec![f32::NAN; m * n];
        gemm(
            View::row_major(&a32, m, k),
            View::row_major(&b32, k, n),
            0.0,
            &mut c32,
        );
        assert!(c32.iter().zip(&want).all(|(&x, &w)| x as f64 == w));
        let mut c0 = vec![3.0f64; 6];
        gemm(
            View::row_major(&[], 2, 0),
            View::row_major(&[], 0, 3),
            0.5,
            &mut c0,
        );
        assert_eq!(c0, vec![1.5; 6]);
    }

    #[test]
    #[should_panic(expected = "out of bounds")]
    fn views_are_bounds_checked() {
        let _ = View::row_major(&[0.0f64; 5], 2, 3);
    }
}
