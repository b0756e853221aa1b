//! The panel team sweep: a decode + pullback of a small batch through a wide
//! network with every layer's product split by **output columns** across a
//! team of threads, one barrier per layer, inside one fork-join.
//!
//! # Why
//! The row-block team ([`PackedMlp::sweep_team`]) gives each thread its rows
//! through the whole network, so each thread streams every weight matrix: on
//! the PointNet decoder (52 rows, `f64`) that is 2 × 15 MB per evaluation from
//! L3 or memory. Split by columns, each weight is streamed by one thread, once,
//! against all the rows (twice the reuse per byte). The price is a barrier
//! after each layer (a thread needs every column of a layer's output before it
//! multiplies by the next layer); everything between two barriers — the
//! product, bias, batch norm, activation and its derivative, and the packing of
//! the next layer's left-hand side — is split by the same columns, so no step
//! runs on one thread while the others wait.
//!
//! Chunks of columns are **claimed** from a counter, never assigned: a helper
//! that starts late (or never) finds them taken and its share done by the
//! others, so a thread waits only for chunks some running thread holds.
//!
//! # Same values as the serial sweep
//! Every output is summed in the same order as [`PackedMlp::forward_work`] and
//! [`PackedMlp::backward_work`] (bias first, then the contraction blocks in
//! order; pointwise operations identical), so the result is bit-identical to
//! the serial sweep and does not depend on the batch or the team.

use super::*;

/// Column chunks per thread of a team (load balance against claim overhead).
const CHUNKS_PER_THREAD: usize = 4;

/// Panels per group of a chunk's product (each contraction block of `A` reused
/// across the group, [`PanelJob`]).
const GROUP: usize = 4;

/// The column chunks of a layer output `width` wide, as panel ranges
/// `(j0, j1)`: the same for a width whether the forward or the backward sweep
/// asks, which is what lets the activation derivatives be stored chunk by
/// chunk ([`Chunk::cols`]).
fn chunk_panels<T: Real>(width: usize, team: usize, c: usize) -> (usize, usize) {
    let panels = width.div_ceil(T::NR);
    let n = chunk_count::<T>(width, team);
    (c * panels / n, (c + 1) * panels / n)
}

fn chunk_count<T: Real>(width: usize, team: usize) -> usize {
    width.div_ceil(T::NR).min(CHUNKS_PER_THREAD * team).max(1)
}

/// A column chunk of a layer's output: panels `j0..j1`, columns `a..b`.
#[derive(Clone, Copy)]
struct Chunk {
    j0: usize,
    j1: usize,
    a: usize,
    b: usize,
}

impl Chunk {
    fn new<T: Real>(width: usize, team: usize, c: usize) -> Self {
        let (j0, j1) = chunk_panels::<T>(width, team, c);
        Self {
            j0,
            j1,
            a: (j0 * T::NR).min(width),
            b: (j1 * T::NR).min(width),
        }
    }

    fn width(&self) -> usize {
        self.b - self.a
    }
}

/// Buffers of one panel team sweep (pooled, so that repeated sweeps of the
/// same shape allocate and clear nothing).
#[derive(Debug, Default)]
pub(crate) struct PanelWork<T> {
    /// `fpack[l]`: the input of layer `l`'s forward product, packed by rows.
    fpack: Vec<Vec<T>>,
    /// `bpack[l]`: the cotangent at layer `l`'s output, packed by rows.
    bpack: Vec<Vec<T>>,
    /// Activation derivatives per slot, `m × width`, chunk after chunk (chunk
    /// `[a, b)` at `m · a`, row-major inside).
    derivs: Vec<Vec<T>>,
    /// One chunk buffer per team member.
    bufs: Vec<Mutex<Vec<T>>>,
}

/// Raw views of a [`PanelWork`]'s buffers, shared by the team: each step
/// writes disjoint parts of some buffers and reads others that no one writes
/// until the next sweep (a barrier between the writing step and the reading
/// one orders them).
#[derive(Clone, Copy)]
struct Shared<T> {
    fpack: [(SendPtr<T>, usize); MAX_LAYERS],
    bpack: [(SendPtr<T>, usize); MAX_LAYERS],
    derivs: [(SendPtr<T>, usize); MAX_SLOTS],
    y: SendPtr<f64>,
    g: SendPtr<f64>,
}

/// Most dense layers and activation slots of a network the panel team runs.
const MAX_LAYERS: usize = 16;
const MAX_SLOTS: usize = 32;

impl<T> Shared<T> {
    /// The packed buffer as a slice.
    ///
    /// # Safety
    /// No thread writes it while the slice lives.
    unsafe fn read(&self, v: (SendPtr<T>, usize)) -> &[T] {
        // SAFETY: the pointer and length of a live buffer of the sweep's
        // PanelWork; no concurrent writer (caller's contract).
        unsafe { std::slice::from_raw_parts(v.0.ptr(), v.1) }
    }
}

/// One layer of the plan: its dense product and the pointwise operations after
/// it (up to the next dense one).
pub(super) struct Layer<'a, T> {
    fwd: &'a Packed<T>,
    bwd: &'a Packed<T>,
    bias: &'a [T],
    post: &'a [POp<T>],
}

impl<T: Real> PackedMlp<T> {
    /// The dense layers with their pointwise tails, when the network starts with
    /// a dense layer and is small enough for [`Shared`]'s fixed arrays (else the
    /// panel team cannot run it).
    pub(super) fn panel_layers(&self) -> Option<Vec<Layer<'_, T>>> {
        let starts: Vec<usize> = (0..self.ops.len())
            .filter(|&i| matches!(self.ops[i], POp::Dense { .. }))
            .collect();
        if starts.first() != Some(&0) || starts.len() > MAX_LAYERS || self.slots > MAX_SLOTS {
            return None;
        }
        let ends = starts[1..].iter().copied().chain([self.ops.len()]);
        let layers = starts
            .iter()
            .zip(ends)
            .map(|(&i, e)| match &self.ops[i] {
                POp::Dense { fwd, bwd, b } => Layer {
                    fwd,
                    bwd,
                    bias: b,
                    post: &self.ops[i + 1..e],
                },
                _ => unreachable!("a layer starts at a dense operation"),
            })
            .collect();
        Some(layers)
    }

    fn take_panel_work(&self) -> PanelWork<T> {
        let w = self.panel_pool.lock().ok().and_then(|mut p| p.pop());
        w.unwrap_or_default()
    }

    fn give_panel_work(&self, w: PanelWork<T>) {
        let held: usize = w
            .fpack
            .iter()
            .chain(&w.bpack)
            .chain(&w.derivs)
            .map(Vec::capacity)
            .sum();
        if held <= POOL_MAX_VALUES {
            if let Ok(mut p) = self.panel_pool.lock() {
                if p.len() < 4 {
                    p.push(w);
                }
            }
        }
    }

    /// [`PackedMlp::sweep`] by a team of `team` threads splitting every layer
    /// by output columns (see the module docs); `layers` from
    /// [`PackedMlp::panel_layers`].
    ///
    /// # Panics
    /// If `mid` returns vectors of the wrong length (or panics itself), or a
    /// team member panics.
    pub(super) fn sweep_panels(
        &self,
        layers: &[Layer<'_, T>],
        x: &[f64],
        m: usize,
        team: usize,
        mid: &mut dyn FnMut(Vec<f64>) -> (Vec<f64>, Vec<f64>),
    ) -> (Vec<f64>, Vec<f64>) {
        let (k, d, nl) = (self.input_dim, self.output_dim, layers.len());
        let isa = Isa::current();
        let max = isa.dispatch(MaxRows);
        let mut w = self.take_panel_work();
        self.size_panel_work(&mut w, layers, m, team);
        // the input, converted (in the caller's chunk buffer) and packed for
        // layer 0: small, on the caller
        {
            let mut xt = w.bufs[0].lock().unwrap_or_else(PoisonError::into_inner);
            xt.clear();
            xt.extend(x.iter().map(|&v| T::from_f64(v)));
            pack_rows(&xt, m, k, max, &mut w.fpack[0]);
        }
        let mut y: Vec<f64> = Vec::with_capacity(m * d);
        let mut g: Vec<f64> = Vec::with_capacity(m * k);
        let sh = shared(&mut w, y.as_mut_ptr(), g.as_mut_ptr());
        // steps: forward 0..nl, then the cotangent's pointwise tail (nl), then
        // backward layers nl−1 … 0 (steps nl+1 … 2·nl)
        let steps = 2 * nl + 1;
        let chunks: Vec<usize> = (0..steps)
            .map(|s| chunk_count::<T>(self.step_width(layers, s), team))
            .collect();
        let team_state = Team::new(steps);
        let cot: OnceLock<Vec<f64>> = OnceLock::new();
        let ctx = StepCtx {
            mlp: self,
            layers,
            sh,
            m,
            max,
            isa,
            team,
            bufs: &w.bufs,
            cot: &cot,
        };
        let (ctx, t, cot) = (&ctx, &team_state, &cot);
        let chunks = &chunks[..];
        let mut out = None;
        rayon::in_place_scope(|s| {
            for h in 1..team {
                s.spawn(move |_| {
                    (0..nl).for_each(|st| t.step(st, chunks[st], h, ctx));
                    t.signal.wait_until(true, || {
                        cot.get().is_some() || t.failed.load(Ordering::Acquire)
                    });
                    if cot.get().is_some() {
                        (nl..steps).for_each(|st| t.step(st, chunks[st], h, ctx));
                    }
                });
            }
            let armed = Alarm(&t.failed, &t.signal);
            (0..nl).for_each(|st| t.step(st, chunks[st], 0, ctx));
            // SAFETY: every chunk of the last forward layer wrote its columns
            // of all m rows of y (the step's barrier ordered those writes).
            unsafe { y.set_len(m * d) };
            let (y2, v) = mid(std::mem::take(&mut y));
            assert!(
                y2.len() == m * d && v.len() == m * d,
                "lasesom-nn: cotangent must be n × output_dim"
            );
            let _ = cot.set(v);
            t.signal.notify();
            (nl..steps).for_each(|st| t.step(st, chunks[st], 0, ctx));
            armed.disarm();
            out = Some(y2);
        });
        // SAFETY: the last backward step wrote every column of all m rows of g.
        unsafe { g.set_len(m * k) };
        self.give_panel_work(w);
        (out.expect("the scope ran"), g)
    }

    /// Output width of step `s` (see [`PackedMlp::sweep_panels`]).
    fn step_width(&self, layers: &[Layer<'_, T>], s: usize) -> usize {
        let nl = layers.len();
        match s {
            s if s < nl => layers[s].fwd.n,
            s if s == nl => self.output_dim,
            s => layers[2 * nl - s].bwd.n,
        }
    }

    /// Sizes the buffers for `m` rows (no clearing: every value is written
    /// before it is read).
    fn size_panel_work(
        &self,
        w: &mut PanelWork<T>,
        layers: &[Layer<'_, T>],
        m: usize,
        team: usize,
    ) {
        let nl = layers.len();
        w.fpack.resize_with(nl, Vec::new);
        w.bpack.resize_with(nl, Vec::new);
        for (l, layer) in layers.iter().enumerate() {
            w.fpack[l].resize(m * layer.fwd.p, T::default());
            w.bpack[l].resize(m * layer.fwd.n, T::default());
        }
        w.derivs.resize_with(self.slots, Vec::new);
        for layer in layers {
            for op in layer.post {
                if let POp::Act { slot, .. } = op {
                    w.derivs[*slot].resize(m * layer.fwd.n, T::default());
                }
            }
        }
        w.bufs.resize_with(team, || Mutex::new(Vec::new()));
    }
}

/// The raw views of `w`'s buffers and the outputs.
fn shared<T: Copy>(w: &mut PanelWork<T>, y: *mut f64, g: *mut f64) -> Shared<T> {
    let view = |v: &mut Vec<T>| (SendPtr(v.as_mut_ptr()), v.len());
    let empty = (SendPtr(std::ptr::null_mut()), 0);
    let mut sh = Shared {
        fpack: [empty; MAX_LAYERS],
        bpack: [empty; MAX_LAYERS],
        derivs: [empty; MAX_SLOTS],
        y: SendPtr(y),
        g: SendPtr(g),
    };
    w.fpack
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| sh.fpack[i] = view(v));
    w.bpack
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| sh.bpack[i] = view(v));
    w.derivs
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| sh.derivs[i] = view(v));
    sh
}

/// The claim and done counters of every step, and the team's wake-up.
struct Team {
    claim: Vec<AtomicUsize>,
    done: Vec<AtomicUsize>,
    failed: AtomicBool,
    signal: Signal,
}

impl Team {
    fn new(steps: usize) -> Self {
        Self {
            claim: (0..steps).map(|_| AtomicUsize::new(0)).collect(),
            done: (0..steps).map(|_| AtomicUsize::new(0)).collect(),
            failed: AtomicBool::new(false),
            signal: Signal::default(),
        }
    }

    /// Claims and runs chunks of step `s` until none are left, then waits
    /// until every claimed chunk is done (the barrier before step `s + 1`).
    fn step<T: Real>(&self, s: usize, chunks: usize, member: usize, ctx: &StepCtx<'_, T>) {
        loop {
            let c = self.claim[s].fetch_add(1, Ordering::AcqRel);
            if c >= chunks {
                break;
            }
            let armed = Alarm(&self.failed, &self.signal);
            ctx.chunk(s, c, member);
            armed.disarm();
            if self.done[s].fetch_add(1, Ordering::AcqRel) + 1 == chunks {
                self.signal.notify();
            }
        }
        self.signal.wait_until(false, || {
            self.done[s].load(Ordering::Acquire) >= chunks || self.failed.load(Ordering::Acquire)
        });
        assert!(
            !self.failed.load(Ordering::Acquire),
            "lasesom-nn: a member of a panel team sweep panicked"
        );
    }
}

/// What a team member needs to run a chunk of any step.
struct StepCtx<'a, T> {
    mlp: &'a PackedMlp<T>,
    layers: &'a [Layer<'a, T>],
    sh: Shared<T>,
    m: usize,
    max: usize,
    isa: Isa,
    team: usize,
    bufs: &'a [Mutex<Vec<T>>],
    cot: &'a OnceLock<Vec<f64>>,
}

impl<T: Real> StepCtx<'_, T> {
    /// Chunk `c` of step `s`, with member `member`'s chunk buffer.
    fn chunk(&self, s: usize, c: usize, member: usize) {
        let nl = self.layers.len();
        let mut buf = self.bufs[member]
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let width = self.mlp.step_width(self.layers, s);
        let ch = Chunk::new::<T>(width, self.team, c);
        if s < nl {
            self.forward_chunk(s, ch, &mut buf);
        } else if s == nl {
            self.cotangent_chunk(ch, &mut buf);
        } else {
            self.backward_chunk(2 * nl - s, ch, &mut buf);
        }
    }

    /// Columns `ch` of layer `l`'s output: bias, product, pointwise tail
    /// (derivatives kept), then packed for layer `l + 1` (or written to `y`).
    fn forward_chunk(&self, l: usize, ch: Chunk, buf: &mut Vec<T>) {
        let (m, layer) = (self.m, &self.layers[l]);
        let cw = ch.width();
        buf.clear();
        for _ in 0..m {
            buf.extend_from_slice(&layer.bias[ch.a..ch.b]);
        }
        // SAFETY: fpack[l] was written by step l − 1 (or before the fork);
        // nobody writes it during step l.
        let ap = unsafe { self.sh.read(self.sh.fpack[l]) };
        self.product(ap, layer.fwd, ch, buf, true);
        for op in layer.post {
            match op {
                POp::Diag { s, t } => buf.chunks_exact_mut(cw).for_each(|row| {
                    for ((y, &s), &t) in row.iter_mut().zip(&s[ch.a..ch.b]).zip(&t[ch.a..ch.b]) {
                        *y = *y * s + t;
                    }
                }),
                POp::Act { f, slot } => {
                    // SAFETY: this member runs chunk ch of step l; the slice
                    // lives for this statement only.
                    let d = unsafe { self.derivs_mut(*slot, ch) };
                    T::activate(*f, buf, Some(d));
                }
                POp::Dense { .. } => unreachable!("a layer's tail is pointwise"),
            }
        }
        if l + 1 < self.layers.len() {
            self.pack_cols(buf, ch, self.sh.fpack[l + 1], layer.fwd.n);
        } else {
            let n = layer.fwd.n;
            for (r, row) in buf.chunks_exact(cw).enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    // SAFETY: row r, column a + c of y (m × n): this chunk's.
                    unsafe { *self.sh.y.ptr().add(r * n + ch.a + c) = v.to_f64() };
                }
            }
        }
    }

    /// Columns `ch` of the cotangent times the last layer's pointwise
    /// derivatives, packed for the last layer's backward product.
    fn cotangent_chunk(&self, ch: Chunk, buf: &mut Vec<T>) {
        let (m, d) = (self.m, self.mlp.output_dim);
        let v = self
            .cot
            .get()
            .expect("the cotangent is set before the backward steps");
        buf.clear();
        for r in 0..m {
            buf.extend(
                v[r * d + ch.a..r * d + ch.b]
                    .iter()
                    .map(|&x| T::from_f64(x)),
            );
        }
        let last = self.layers.len() - 1;
        self.pull_tail(self.layers[last].post, ch, buf);
        self.pack_cols(buf, ch, self.sh.bpack[last], d);
    }

    /// Columns `ch` of the cotangent at layer `l`'s input: the product with
    /// `W`, times layer `l − 1`'s pointwise derivatives, packed for layer
    /// `l − 1` (or written to `g`).
    fn backward_chunk(&self, l: usize, ch: Chunk, buf: &mut Vec<T>) {
        let (m, layer) = (self.m, &self.layers[l]);
        let cw = ch.width();
        buf.clear();
        buf.resize(m * cw, T::default());
        // SAFETY: bpack[l] was written by the step before; nobody writes it now.
        let ap = unsafe { self.sh.read(self.sh.bpack[l]) };
        self.product(ap, layer.bwd, ch, buf, false);
        if l > 0 {
            self.pull_tail(self.layers[l - 1].post, ch, buf);
            self.pack_cols(buf, ch, self.sh.bpack[l - 1], layer.bwd.n);
        } else {
            let k = layer.bwd.n;
            for (r, row) in buf.chunks_exact(cw).enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    // SAFETY: row r, column a + c of g (m × k): this chunk's.
                    unsafe { *self.sh.g.ptr().add(r * k + ch.a + c) = v.to_f64() };
                }
            }
        }
    }

    /// `buf (+)= A · B[:, a..b]` (`buf`: `m × (b − a)`, row-major).
    fn product(&self, ap: &[T], b: &Packed<T>, ch: Chunk, buf: &mut [T], accumulate: bool) {
        debug_assert_eq!(buf.len(), self.m * ch.width());
        self.isa.dispatch(PanelJob {
            ap,
            m: self.m,
            max: self.max,
            b,
            c: SendPtr(buf.as_mut_ptr()),
            ldc: ch.width(),
            accumulate,
            j0: ch.j0,
            j1: ch.j1,
            group: GROUP,
        });
    }

    /// The backward of a pointwise tail on columns `ch` (last operation first).
    fn pull_tail(&self, post: &[POp<T>], ch: Chunk, buf: &mut [T]) {
        let cw = ch.width();
        for op in post.iter().rev() {
            match op {
                POp::Diag { s, .. } => buf.chunks_exact_mut(cw).for_each(|row| {
                    row.iter_mut()
                        .zip(&s[ch.a..ch.b])
                        .for_each(|(x, &s)| *x = *x * s);
                }),
                POp::Act { slot, .. } => {
                    // SAFETY: this member runs chunk ch of the current backward
                    // step; the forward writes to the block ended at an earlier
                    // barrier; the slice lives for this statement only.
                    let d = unsafe { self.derivs_mut(*slot, ch) };
                    buf.iter_mut().zip(d.iter()).for_each(|(x, &d)| *x = *x * d);
                }
                POp::Dense { .. } => unreachable!("a layer's tail is pointwise"),
            }
        }
    }

    /// Chunk `ch`'s block of the derivatives of `slot` (`m × (b − a)` at `m · a`),
    /// a mutable slice handed out from `&self` (the team shares the buffers).
    ///
    /// # Safety
    /// The caller must be the team member running chunk `ch` in the current
    /// step, and no other reference to this block may be alive: the block of a
    /// chunk is touched only by the member running that chunk (forward: written;
    /// backward: read, in a later step after a barrier), never by two threads at
    /// once, and the returned slice must not outlive the step.
    #[allow(clippy::mut_from_ref)]
    unsafe fn derivs_mut(&self, slot: usize, ch: Chunk) -> &mut [T] {
        let (p, len) = self.sh.derivs[slot];
        assert!(self.m * ch.b <= len, "derivative slot sized for the layer");
        // SAFETY: in bounds (asserted); exclusive for this chunk and step by the
        // caller's contract.
        unsafe { std::slice::from_raw_parts_mut(p.ptr().add(self.m * ch.a), self.m * ch.width()) }
    }

    /// Writes `buf`'s columns (`m × (b − a)`, row-major) as columns `a..b` of the
    /// `m × p` matrix packed by [`pack_rows`] at `dst`.
    fn pack_cols(&self, buf: &[T], ch: Chunk, dst: (SendPtr<T>, usize), p: usize) {
        let (m, cw) = (self.m, ch.width());
        assert_eq!(dst.1, m * p, "packed buffer sized for the layer");
        for (r0, mr) in row_groups(m, self.max) {
            for r in 0..mr {
                let src = &buf[(r0 + r) * cw..(r0 + r + 1) * cw];
                for (c, &v) in src.iter().enumerate() {
                    // SAFETY: index r0·p + (a + c)·mr + r < m·p (asserted size):
                    // column a + c of the packed matrix, this chunk's only.
                    unsafe { *dst.0.ptr().add(r0 * p + (ch.a + c) * mr + r) = v };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Layer, Mlp};
    use rand::{Rng, SeedableRng};

    /// Ragged widths (not multiples of any panel), batch norm, every activation.
    fn net(rng: &mut rand_chacha::ChaCha8Rng) -> Mlp {
        let mut lin = |out: usize, inp: usize| {
            let s = 1.5 / (inp as f64).sqrt();
            let w = (0..out * inp).map(|_| rng.random_range(-s..s)).collect();
            let b = (0..out).map(|_| rng.random_range(-0.3..0.3)).collect();
            Layer::linear_from_vec(out, inp, w, b).unwrap()
        };
        let bn = |c: usize| Layer::BatchNorm {
            gamma: (0..c).map(|i| 0.5 + (i % 7) as f64 * 0.1).collect(),
            beta: (0..c).map(|i| (i % 5) as f64 * 0.05 - 0.1).collect(),
            running_mean: (0..c).map(|i| (i % 3) as f64 * 0.02).collect(),
            running_var: (0..c).map(|i| 0.8 + (i % 4) as f64 * 0.1).collect(),
            eps: 1e-5,
        };
        let layers = vec![
            lin(37, 5),
            bn(37),
            Layer::Tanh,
            lin(170, 37),
            Layer::LeakyRelu(0.1),
            lin(333, 170),
            bn(333),
            Layer::Sigmoid,
            lin(45, 333),
            Layer::Relu,
        ];
        Mlp::new(5, layers).unwrap()
    }

    /// The serial sweep (one block, no parallel products): `(y, Jᵀ v)`.
    fn serial<T: Real>(p: &PackedMlp<T>, x: &[f64], v: &[f64], m: usize) -> (Vec<f64>, Vec<f64>) {
        let mut w = p.take_work();
        p.forward_work(x, m, &mut w, true, false);
        let y = w.cur.iter().map(|&x| x.to_f64()).collect();
        w.cur.clear();
        w.cur.extend(v.iter().map(|&x| T::from_f64(x)));
        p.backward_work(m, &mut w, false);
        (y, w.cur.iter().map(|&x| x.to_f64()).collect())
    }

    fn check<T: Real>(mlp: &Mlp, rng: &mut rand_chacha::ChaCha8Rng) {
        let p = mlp.pack::<T>();
        let layers = p.panel_layers().expect("the net starts with a dense layer");
        let (k, d) = (mlp.input_dim(), mlp.output_dim());
        for m in [1usize, 7, 13, 52] {
            let x: Vec<f64> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let v: Vec<f64> = (0..m * d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let want = serial(&p, &x, &v, m);
            for (threads, team) in [(1, 1), (1, 3), (2, 2), (3, 3), (3, 2)] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                for _ in 0..2 {
                    let mut seen = None;
                    let got = pool.install(|| {
                        p.sweep_panels(&layers, &x, m, team, &mut |y| {
                            seen = Some(y.clone());
                            (y, v.clone())
                        })
                    });
                    assert_eq!(got, want, "m={m} threads={threads} team={team}");
                    assert_eq!(seen.as_ref(), Some(&want.0));
                }
            }
        }
    }

    /// The panel team gives the serial sweep's values bit for bit, whatever the
    /// team (more members than threads included: they find their chunks
    /// taken), batch and workspace reuse, in `f64` and `f32`.
    #[test]
    fn panel_team_is_bitwise_the_serial_sweep() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let mlp = net(&mut rng);
        check::<f64>(&mlp, &mut rng);
        check::<f32>(&mlp, &mut rng);
    }

    /// A panicking cotangent and a cotangent of the wrong length propagate as
    /// panics (the helpers stop instead of waiting), and the next sweep works.
    #[test]
    fn panel_team_survives_a_panicking_cotangent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(43);
        let mlp = net(&mut rng);
        let p = mlp.pack::<f64>();
        let layers = p.panel_layers().unwrap();
        let (k, d, m) = (mlp.input_dim(), mlp.output_dim(), 30);
        let x: Vec<f64> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let v: Vec<f64> = (0..m * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let boom = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| p.sweep_panels(&layers, &x, m, 2, &mut |_| panic!("cotangent failed")))
        }));
        assert!(boom.is_err());
        let wrong = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| p.sweep_panels(&layers, &x, m, 2, &mut |y| (y, vec![0.0; 3])))
        }));
        assert!(wrong.is_err());
        let got = pool.install(|| p.sweep_panels(&layers, &x, m, 2, &mut |y| (y, v.clone())));
        assert_eq!(got, serial(&p, &x, &v, m));
    }
}
