//! Safe wrappers around the `gemm` crate's f64 GEMM (runtime-dispatched AVX2 /
//! AVX-512 kernels, single-threaded here: we parallelise with rayon) and
//! the row-parallel split used when one product is big and the batch is small.

/// A borrowed strided `rows × cols` view: entry `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub data: &'a [f64],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> View<'a> {
    /// A row-major `rows × cols` view.
    pub fn row_major(data: &'a [f64], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major `rows × cols` matrix, seen as `cols × rows`.
    pub fn transposed(data: &'a [f64], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows: cols,
            cols: rows,
            rs: 1,
            cs: cols,
        }
    }

    fn check(&self) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.rs + (self.cols - 1) * self.cs;
            assert!(last < self.data.len(), "gemm view out of bounds");
        }
    }
}

/// `C ← A·B + beta·C` with `C` row-major `m × n` (`c.len() == m * n`).
///
/// # Panics
/// If the dimensions disagree or a view reaches outside its slice (internal bug).
pub(crate) fn gemm(a: View<'_>, b: View<'_>, beta: f64, c: &mut [f64]) {
    gemm_with(a, b, beta, c, gemm::Parallelism::None);
}

fn gemm_with(a: View<'_>, b: View<'_>, beta: f64, c: &mut [f64], par: gemm::Parallelism) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "gemm: inner dimensions");
    assert_eq!(c.len(), m * n, "gemm: output size");
    a.check();
    b.check();
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if beta == 0.0 {
            c.fill(0.0);
        } else {
            c.iter_mut().for_each(|x| *x *= beta);
        }
        return;
    }
    // SAFETY: the bounds of A and B were checked above (every index
    // i*rs + j*cs with i < rows, j < cols lies inside the slice); C is a distinct,
    // exclusively borrowed row-major m×n slice of exactly m*n elements.
    // gemm computes dst ← alpha·dst + beta·lhs·rhs (dst read only when read_dst).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            beta != 0.0,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            beta,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// Multiply-adds below which a product is not worth splitting across threads.
const PAR_MIN_FMA: usize = 1 << 21;

/// As [`gemm`], but lets the `gemm` crate split the product across the current
/// rayon pool when `parallel` is set and the product is big enough to pay for it
/// (it splits along the output columns too, which is what helps a small batch:
/// each thread then streams only part of the weight matrix).
pub(crate) fn gemm_par(a: View<'_>, b: View<'_>, beta: f64, c: &mut [f64], parallel: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let threads = rayon::current_num_threads();
    if !parallel || threads < 2 || m * k * n < PAR_MIN_FMA {
        gemm(a, b, beta, c);
    } else {
        gemm_with(a, b, beta, c, gemm::Parallelism::Rayon(threads));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: View<'_>, b: View<'_>) -> Vec<f64> {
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
}
