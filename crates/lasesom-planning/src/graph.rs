//! The undirected kNN graph over a data set's codes, its connected components and
//! shortest paths (the paper's S_low).
//!
//! The graph is scikit-learn's `kneighbors_graph(Z, k, mode="distance")`
//! symmetrised as `G.maximum(G.T)`: `i — j` is an edge when `j` is among the `k`
//! nearest neighbours of `i` or `i` among those of `j`. It is stored in CSR form
//! (rows sorted by neighbour index). Edge weights are either the Euclidean latent
//! distance or, with a decoder, the manifold length of the straight latent segment
//! (Riemannian edge costs, Chen et al. 2019).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use lasesom_core::{CoreError, Decoder, Mat};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{param, PlanningError, Result};
use crate::knn::{KnnIndex, Neighbors};

/// How edges are weighted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeKind {
    /// Euclidean distance between the two codes.
    #[default]
    Euclidean,
    /// Length in data space of the decoded straight segment between the codes:
    /// `Σ_s ‖g(z(t_{s+1})) − g(z(t_s))‖` over `segment_samples` equal sub-steps.
    Riemannian,
}

/// An undirected weighted graph in CSR form.
///
/// # Shapes
/// `offsets` has `n + 1` entries; row `i`'s neighbours are
/// `targets[offsets[i]..offsets[i+1]]` (sorted ascending) with weights at the same
/// positions in `weights`. Every edge is stored in both rows with the same weight.
#[derive(Clone, Debug, PartialEq)]
pub struct KnnGraph {
    /// The `k` the graph was built with (0 for graphs built from an edge list).
    pub k: usize,
    /// How the weights were computed.
    pub edge_kind: EdgeKind,
    /// Row offsets, `n + 1` entries.
    pub offsets: Vec<usize>,
    /// Column indices.
    pub targets: Vec<u32>,
    /// Edge weights (≥ 0).
    pub weights: Vec<f64>,
}

/// A shortest path between two nodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraphPath {
    /// Nodes from source to target (inclusive).
    pub nodes: Vec<usize>,
    /// Sum of edge weights along the path.
    pub cost: f64,
    /// Nodes settled (popped with their final distance) before the search stopped.
    pub settled: usize,
}

/// Connected components (union-find).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Components {
    /// Component id of each node, `0..count`, numbered by their smallest node.
    pub labels: Vec<u32>,
    /// Number of components.
    pub count: usize,
    /// Size of each component.
    pub sizes: Vec<usize>,
}

/// Single-source shortest distances and predecessors.
#[derive(Clone, Debug, PartialEq)]
pub struct ShortestPathTree {
    /// Distance from the source (`f64::INFINITY` where unreachable).
    pub dist: Vec<f64>,
    /// Predecessor on a shortest path (`u32::MAX` for the source and unreachable nodes).
    pub pred: Vec<u32>,
}

/// Union-find with path halving and union by size.
#[derive(Clone, Debug)]
pub struct UnionFind {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl UnionFind {
    /// `n` singleton sets.
    pub fn new(n: usize) -> Self {
        Self {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    /// Representative of `x`'s set.
    pub fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = self.parent[x as usize];
        }
        x
    }

    /// Merges the sets of `a` and `b`; true when they were different.
    pub fn union(&mut self, a: u32, b: u32) -> bool {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        if self.size[ra as usize] < self.size[rb as usize] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb as usize] = ra;
        self.size[ra as usize] += self.size[rb as usize];
        true
    }
}

#[derive(Clone, Copy, PartialEq)]
struct HeapItem {
    key: f64,
    node: u32,
}
impl Eq for HeapItem {}
impl Ord for HeapItem {
    fn cmp(&self, o: &Self) -> Ordering {
        // min-heap on key, then on node
        o.key
            .total_cmp(&self.key)
            .then_with(|| o.node.cmp(&self.node))
    }
}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Options for [`KnnGraph::build`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GraphConfig {
    /// Neighbours per node before symmetrisation.
    pub k: usize,
    /// Edge weights.
    pub edge_kind: EdgeKind,
    /// Sub-steps per edge for [`EdgeKind::Riemannian`] (≥ 1; the segment is decoded
    /// at `segment_samples + 1` points).
    pub segment_samples: usize,
}

impl Default for GraphConfig {
    /// k = 12 (the paper's best k), Euclidean weights, 8 sub-steps.
    fn default() -> Self {
        Self {
            k: 12,
            edge_kind: EdgeKind::Euclidean,
            segment_samples: 8,
        }
    }
}

const EDGE_BATCH: usize = 2048;

impl KnnGraph {
    /// Builds the symmetrised kNN graph of the rows of `codes`.
    ///
    /// # Shapes
    /// `codes` is `n × k_latent`; a decoder (needed for Riemannian weights) must
    /// take `k_latent`-wide codes.
    ///
    /// # Errors
    /// [`PlanningError::Param`] when `k` is 0 or `k ≥ n`, when Riemannian weights
    /// are asked for without a decoder or with `segment_samples = 0`;
    /// [`CoreError::Dim`] when the decoder's latent width differs; the errors of
    /// [`KnnIndex::new`].
    pub fn build(codes: &Mat, cfg: &GraphConfig, decoder: Option<&dyn Decoder>) -> Result<Self> {
        let index = KnnIndex::new(codes)?;
        let nb = index.query_self(cfg.k)?;
        Self::from_neighbors(codes, &nb, cfg, decoder)
    }

    /// Builds the graph from precomputed self-neighbours (see [`KnnIndex::query_self`]).
    ///
    /// # Errors
    /// As [`KnnGraph::build`].
    pub fn from_neighbors(
        codes: &Mat,
        nb: &Neighbors,
        cfg: &GraphConfig,
        decoder: Option<&dyn Decoder>,
    ) -> Result<Self> {
        let n = codes.rows;
        if nb.len() != n {
            return Err(CoreError::Dim {
                what: "neighbour lists (one per code)".into(),
                expected: n,
                got: nb.len(),
            }
            .into());
        }
        if cfg.edge_kind == EdgeKind::Riemannian {
            let dec = decoder
                .ok_or_else(|| param("edge_kind", "Riemannian edge costs need a decoder"))?;
            if dec.latent_dim() != codes.cols {
                return Err(CoreError::Dim {
                    what: "decoder latent dimension".into(),
                    expected: codes.cols,
                    got: dec.latent_dim(),
                }
                .into());
            }
            if cfg.segment_samples == 0 {
                return Err(param("segment_samples", "must be at least 1"));
            }
        }
        let k = nb.k;
        let (offsets, targets, weights) = symmetrise(nb, n);
        let mut g = KnnGraph {
            k,
            edge_kind: EdgeKind::Euclidean,
            offsets,
            targets,
            weights,
        };
        if cfg.edge_kind == EdgeKind::Riemannian {
            g.set_riemannian_weights(codes, decoder.expect("checked"), cfg.segment_samples);
        }
        Ok(g)
    }

    /// A graph from an undirected edge list (duplicates keep the smaller weight).
    ///
    /// # Errors
    /// [`PlanningError::Index`] for an endpoint ≥ `n`, [`PlanningError::Param`] for a
    /// negative or non-finite weight.
    pub fn from_edges(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self> {
        let mut rows: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for &(a, b, w) in edges {
            for x in [a, b] {
                if x >= n {
                    return Err(PlanningError::Index {
                        what: "graph nodes".into(),
                        index: x,
                        len: n,
                    });
                }
            }
            if !(w.is_finite() && w >= 0.0) {
                return Err(param(
                    "edge weight",
                    format!("must be finite and >= 0, got {w}"),
                ));
            }
            rows[a].push((b as u32, w));
            if a != b {
                rows[b].push((a as u32, w));
            }
        }
        let mut offsets = vec![0];
        let (mut targets, mut weights) = (Vec::new(), Vec::new());
        for r in &mut rows {
            r.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
            r.dedup_by_key(|e| e.0);
            for &(j, w) in r.iter() {
                targets.push(j);
                weights.push(w);
            }
            offsets.push(targets.len());
        }
        Ok(KnnGraph {
            k: 0,
            edge_kind: EdgeKind::Euclidean,
            offsets,
            targets,
            weights,
        })
    }

    /// Replaces every weight with the decoded length of its straight latent segment.
    fn set_riemannian_weights(&mut self, codes: &Mat, dec: &dyn Decoder, samples: usize) {
        let n = self.num_nodes();
        let kd = codes.cols;
        // one weight per undirected edge i < j
        let edges: Vec<(u32, u32)> = (0..n)
            .flat_map(|i| {
                let r = self.offsets[i]..self.offsets[i + 1];
                self.targets[r]
                    .iter()
                    .filter(move |&&j| j as usize > i)
                    .map(move |&j| (i as u32, j))
            })
            .collect();
        let ends = dec.decode(codes); // n × D, shared by all edges
        let dd = ends.cols;
        let lens: Vec<f64> = edges
            .par_chunks(EDGE_BATCH)
            .flat_map_iter(|chunk| {
                let inner = samples - 1;
                let mut z = Mat::zeros(chunk.len() * inner, kd);
                for (e, &(a, b)) in chunk.iter().enumerate() {
                    let (za, zb) = (codes.row(a as usize), codes.row(b as usize));
                    for s in 1..samples {
                        let t = s as f64 / samples as f64;
                        let row = z.row_mut(e * inner + s - 1);
                        for c in 0..kd {
                            row[c] = za[c] + t * (zb[c] - za[c]);
                        }
                    }
                }
                let x = if inner > 0 {
                    dec.decode(&z)
                } else {
                    Mat::zeros(0, dd)
                };
                chunk
                    .iter()
                    .enumerate()
                    .map(|(e, &(a, b))| {
                        let pt = |s: usize| -> &[f64] {
                            if s == 0 {
                                ends.row(a as usize)
                            } else if s == samples {
                                ends.row(b as usize)
                            } else {
                                x.row(e * inner + s - 1)
                            }
                        };
                        (0..samples).map(|s| euclid(pt(s), pt(s + 1))).sum::<f64>()
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        for (&(a, b), &l) in edges.iter().zip(&lens) {
            let (a, b) = (a as usize, b as usize);
            let pa = self.offsets[a]
                + self.targets[self.offsets[a]..self.offsets[a + 1]]
                    .binary_search(&(b as u32))
                    .expect("edge");
            let pb = self.offsets[b]
                + self.targets[self.offsets[b]..self.offsets[b + 1]]
                    .binary_search(&(a as u32))
                    .expect("edge");
            self.weights[pa] = l;
            self.weights[pb] = l;
        }
        self.edge_kind = EdgeKind::Riemannian;
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of undirected edges (self-loops count once).
    pub fn num_edges(&self) -> usize {
        let loops = (0..self.num_nodes())
            .filter(|&i| self.neighbors(i).0.contains(&(i as u32)))
            .count();
        (self.targets.len() - loops) / 2 + loops
    }

    /// Neighbours of node `i` and the edge weights.
    pub fn neighbors(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.offsets[i]..self.offsets[i + 1];
        (&self.targets[r.clone()], &self.weights[r])
    }

    /// Connected components by union-find.
    pub fn components(&self) -> Components {
        let n = self.num_nodes();
        let mut uf = UnionFind::new(n);
        for i in 0..n {
            for &j in self.neighbors(i).0 {
                if (j as usize) > i {
                    uf.union(i as u32, j);
                }
            }
        }
        components_of(&mut uf, n)
    }

    fn check_node(&self, what: &str, i: usize) -> Result<()> {
        if i >= self.num_nodes() {
            return Err(PlanningError::Index {
                what: format!("graph nodes ({what})"),
                index: i,
                len: self.num_nodes(),
            });
        }
        Ok(())
    }

    /// Dijkstra from `source`, stopping as soon as `target` is settled.
    ///
    /// # Errors
    /// [`PlanningError::Index`] for a node out of range;
    /// [`PlanningError::Disconnected`] (with `connecting_k: None`, `max_k: k`) when
    /// the target is unreachable — [`crate::planning`] fills in the k that connects.
    pub fn shortest_path(&self, source: usize, target: usize) -> Result<GraphPath> {
        self.search(source, target, |_| 0.0)
    }

    /// A* from `source` to `target` with a heuristic `h(node)` that never
    /// overestimates the remaining cost and is consistent (`h(u) ≤ w(u,v) + h(v)`);
    /// with `h = 0` this is Dijkstra.
    ///
    /// # Errors
    /// As [`KnnGraph::shortest_path`].
    pub fn astar(
        &self,
        source: usize,
        target: usize,
        h: impl Fn(usize) -> f64,
    ) -> Result<GraphPath> {
        self.search(source, target, h)
    }

    /// A* with the Euclidean distance to the target's code as heuristic (admissible
    /// and consistent for [`EdgeKind::Euclidean`] weights, by the triangle inequality).
    ///
    /// # Errors
    /// [`PlanningError::Param`] when the weights are not Euclidean or the code count
    /// differs from the node count; otherwise as [`KnnGraph::shortest_path`].
    pub fn astar_euclidean(&self, codes: &Mat, source: usize, target: usize) -> Result<GraphPath> {
        if self.edge_kind != EdgeKind::Euclidean {
            return Err(param(
                "astar_euclidean",
                "the Euclidean heuristic is only admissible for Euclidean edge weights",
            ));
        }
        if codes.rows != self.num_nodes() {
            return Err(CoreError::Dim {
                what: "codes (one per graph node)".into(),
                expected: self.num_nodes(),
                got: codes.rows,
            }
            .into());
        }
        self.check_node("target", target)?;
        let zt = codes.row(target);
        self.search(source, target, |v| euclid(codes.row(v), zt))
    }

    fn search(&self, source: usize, target: usize, h: impl Fn(usize) -> f64) -> Result<GraphPath> {
        self.check_node("source", source)?;
        self.check_node("target", target)?;
        let n = self.num_nodes();
        let mut dist = huge_vec(n, f64::INFINITY);
        let mut pred = huge_vec(n, u32::MAX);
        let mut done = vec![false; n];
        let mut heap = BinaryHeap::with_capacity(1024);
        dist[source] = 0.0;
        heap.push(HeapItem {
            key: h(source),
            node: source as u32,
        });
        let mut settled = 0;
        while let Some(HeapItem { node, .. }) = heap.pop() {
            let u = node as usize;
            if done[u] {
                continue;
            }
            done[u] = true;
            settled += 1;
            if u == target {
                let mut nodes = vec![target];
                let mut v = target;
                while pred[v] != u32::MAX {
                    v = pred[v] as usize;
                    nodes.push(v);
                }
                nodes.reverse();
                return Ok(GraphPath {
                    nodes,
                    cost: dist[target],
                    settled,
                });
            }
            let du = dist[u];
            let (ts, ws) = self.neighbors(u);
            for (&v, &w) in ts.iter().zip(ws) {
                let vu = v as usize;
                let nd = du + w;
                if nd < dist[vu] && !done[vu] {
                    dist[vu] = nd;
                    pred[vu] = node;
                    heap.push(HeapItem {
                        key: nd + h(vu),
                        node: v,
                    });
                }
            }
        }
        Err(PlanningError::Disconnected {
            start: source,
            target,
            k: self.k,
            components: self.components().count,
            connecting_k: None,
            max_k: self.k,
        })
    }

    /// Dijkstra between two node sets through virtual endpoints: the path starts at
    /// a virtual source joined to each `(node, weight)` of `sources` and ends at a
    /// virtual target joined to each of `targets` (how a code that is not a data
    /// point enters the graph: through its nearest data codes). Stops as soon as the
    /// virtual target is settled.
    ///
    /// Returns the data nodes of the path (without the virtual endpoints) and its
    /// total cost including both virtual edges.
    ///
    /// # Errors
    /// [`PlanningError::Index`] for a node out of range, [`PlanningError::Empty`] for
    /// an empty set, [`PlanningError::Disconnected`] (`start`/`target` = the first
    /// node of each set) when no path exists.
    pub fn shortest_path_between(
        &self,
        sources: &[(usize, f64)],
        targets: &[(usize, f64)],
    ) -> Result<GraphPath> {
        self.check_endpoint_sets(sources, targets)?;
        let n = self.num_nodes();
        let virt = n as u32; // the virtual target
        let mut exit = vec![f64::INFINITY; n];
        for &(v, w) in targets {
            exit[v] = exit[v].min(w);
        }
        let mut dist = huge_vec(n + 1, f64::INFINITY);
        let mut pred = huge_vec(n + 1, u32::MAX);
        let mut done = vec![false; n + 1];
        let mut heap = BinaryHeap::with_capacity(1024);
        for &(v, w) in sources {
            if w < dist[v] {
                dist[v] = w;
                heap.push(HeapItem {
                    key: w,
                    node: v as u32,
                });
            }
        }
        let mut settled = 0;
        while let Some(HeapItem { node, key }) = heap.pop() {
            let u = node as usize;
            if done[u] {
                continue;
            }
            done[u] = true;
            settled += 1;
            if node == virt {
                return Ok(GraphPath {
                    nodes: path_to(&pred, pred[n]),
                    cost: key,
                    settled,
                });
            }
            if exit[u].is_finite() && key + exit[u] < dist[n] {
                dist[n] = key + exit[u];
                pred[n] = node;
                heap.push(HeapItem {
                    key: dist[n],
                    node: virt,
                });
            }
            let (ts, ws) = self.neighbors(u);
            for (&v, &w) in ts.iter().zip(ws) {
                let nd = key + w;
                if nd < dist[v as usize] {
                    dist[v as usize] = nd;
                    pred[v as usize] = node;
                    heap.push(HeapItem { key: nd, node: v });
                }
            }
        }
        Err(PlanningError::Disconnected {
            start: sources[0].0,
            target: targets[0].0,
            k: self.k,
            components: self.components().count,
            connecting_k: None,
            max_k: self.k,
        })
    }

    /// Both endpoint sets are non-empty, their nodes in range and their edge
    /// weights finite and non-negative.
    fn check_endpoint_sets(
        &self,
        sources: &[(usize, f64)],
        targets: &[(usize, f64)],
    ) -> Result<()> {
        if sources.is_empty() || targets.is_empty() {
            return Err(PlanningError::Empty(
                "source or target set of the graph search".into(),
            ));
        }
        for &(v, w) in sources.iter().chain(targets) {
            self.check_node("endpoint set", v)?;
            if !(w.is_finite() && w >= 0.0) {
                return Err(param(
                    "endpoint edge weight",
                    format!("must be finite and >= 0, got {w}"),
                ));
            }
        }
        Ok(())
    }

    /// Dijkstra from `source` to every node (no early exit), as scipy's `dijkstra`.
    ///
    /// Nodes are settled in batches: with `w` the smallest edge weight and `d` the
    /// smallest key in the queue, every queued node with key `< fl(d + w)` is final
    /// (any other path to it costs at least `fl(d + w)`: rounding is monotone), so
    /// the whole batch is taken at once and its rows, distances and neighbours'
    /// distances are prefetched a few nodes ahead. The distances are those of the
    /// one-node-at-a-time loop, bit for bit (each is the minimum of
    /// `fl(dist[u] + w(u, v))` over the same final `dist[u]`); among predecessors
    /// realising the same distance, the first one relaxed is kept.
    ///
    /// # Shapes
    /// `dist` and `pred` have one entry per node.
    ///
    /// # Errors
    /// [`PlanningError::Index`] for a source out of range.
    pub fn shortest_path_tree(&self, source: usize) -> Result<ShortestPathTree> {
        self.check_node("source", source)?;
        let n = self.num_nodes();
        let w_min = min_weight(&self.weights);
        let mut lab = Labels {
            dist: huge_vec(n, f64::INFINITY),
            pred: huge_vec(n, u32::MAX),
        };
        lab.dist[source] = 0.0;
        // keys are non-negative finite f64, which order like their bit patterns, and
        // Dijkstra pops them in non-decreasing order: a radix heap applies. An entry
        // is stale when its key exceeds the node's distance (a node is pushed again
        // only with a strictly smaller one).
        let mut heap = RadixHeap::new();
        heap.push(0.0f64.to_bits(), source as u32);
        let mut batch = Vec::new();
        while heap.pop_batch(w_min, &mut batch) {
            self.settle(&batch, &mut lab, &mut heap);
        }
        Ok(ShortestPathTree {
            dist: lab.dist,
            pred: lab.pred,
        })
    }

    /// Relaxes the edges of a batch of final nodes (stale entries skipped), with
    /// software prefetches of the rows and labels of the nodes a few places ahead.
    fn settle(&self, batch: &[(u64, u32)], lab: &mut Labels, heap: &mut RadixHeap) {
        for (i, &(kb, node)) in batch.iter().enumerate() {
            if let Some(&(_, a)) = batch.get(i + AHEAD_LABEL) {
                prefetch(&self.offsets[a as usize]);
                prefetch(&lab.dist[a as usize]);
            }
            if let Some(&(_, a)) = batch.get(i + AHEAD_ROW) {
                let r = self.offsets[a as usize]..self.offsets[a as usize + 1];
                prefetch_stream(&self.targets[r.clone()]);
                prefetch_stream(&self.weights[r]);
            }
            if let Some(&(_, a)) = batch.get(i + AHEAD_NEIGHBOURS) {
                for &v in self.neighbors(a as usize).0 {
                    prefetch(&lab.dist[v as usize]);
                }
            }
            let (u, key) = (node as usize, f64::from_bits(kb));
            if key > lab.dist[u] {
                continue;
            }
            let (ts, ws) = self.neighbors(u);
            for (&v, &w) in ts.iter().zip(ws) {
                let nd = key + w;
                if nd < lab.dist[v as usize] {
                    lab.dist[v as usize] = nd;
                    lab.pred[v as usize] = node;
                    heap.push(nd.to_bits(), v);
                }
            }
        }
    }
}

/// Batch positions ahead of the current node at which [`KnnGraph::settle`] prefetches
/// a node's row offsets and label, its row, and its neighbours' labels.
const AHEAD_LABEL: usize = 24;
const AHEAD_ROW: usize = 12;
const AHEAD_NEIGHBOURS: usize = 4;

/// Tentative distances and predecessors of a search (apart: the distances, read at
/// every relaxation, stay denser in cache).
struct Labels {
    dist: Vec<f64>,
    pred: Vec<u32>,
}

/// The nodes of the path ending at `last`, in order, read back through `pred`
/// (`u32::MAX` marks a path's first node).
fn path_to(pred: &[u32], last: u32) -> Vec<usize> {
    let mut nodes = Vec::new();
    let mut v = last;
    while v != u32::MAX {
        nodes.push(v as usize);
        v = pred[v as usize];
    }
    nodes.reverse();
    nodes
}

/// The smallest weight (`+∞` for no edges).
fn min_weight(w: &[f64]) -> f64 {
    let mut m = [f64::INFINITY; 4];
    let mut chunks = w.chunks_exact(4);
    for c in &mut chunks {
        for (mi, &x) in m.iter_mut().zip(c) {
            *mi = if x < *mi { x } else { *mi };
        }
    }
    chunks
        .remainder()
        .iter()
        .chain(&m)
        .fold(f64::INFINITY, |a, &x| if x < a { x } else { a })
}

/// `n` copies of `v` in memory the kernel is asked to back with transparent huge
/// pages (Linux `madvise(MADV_HUGEPAGE)` before the first touch; elsewhere, or when
/// the kernel declines, ordinary pages). Graph searches access these arrays at
/// random: with 4 KiB pages nearly every access also misses the TLB.
pub(crate) fn huge_vec<T: Copy>(n: usize, v: T) -> Vec<T> {
    let mut out = Vec::with_capacity(n);
    lasesom_kernels::advise_huge_pages(out.as_ptr() as usize, n * std::mem::size_of::<T>());
    out.resize(n, v);
    out
}

/// A hint to bring the cache line of `x` into L1 (no effect off x86-64).
#[inline(always)]
fn prefetch<T>(x: &T) {
    lasesom_kernels::prefetch(x, lasesom_kernels::Prefetch::L1);
}

/// A non-temporal prefetch of every cache line of `xs` (read once: kept out of the
/// outer caches, so the labels stay there).
#[inline(always)]
fn prefetch_stream<T>(xs: &[T]) {
    let one = |x: &T| lasesom_kernels::prefetch(x, lasesom_kernels::Prefetch::Stream);
    let step = (64 / std::mem::size_of::<T>()).max(1);
    xs.iter().step_by(step).for_each(one);
    if let Some(last) = xs.last() {
        one(last);
    }
}

/// A monotone priority queue on `u64` keys (Ahuja et al.'s radix heap): bucket `b`
/// holds keys whose highest bit differing from the last popped key is bit `b − 1`
/// (bucket 0: equal to it), so lower buckets hold smaller keys. Pushed keys must be
/// ≥ the last popped key.
struct RadixHeap {
    last: u64,
    buckets: Vec<Vec<(u64, u32)>>,
    /// The first non-empty bucket above 0 and its smallest key, once looked up (kept
    /// up to date by `push`, dropped when a push lands in a lower bucket).
    peek: Option<(usize, u64)>,
}

impl RadixHeap {
    fn new() -> Self {
        Self {
            last: 0,
            buckets: (0..65).map(|_| Vec::new()).collect(),
            peek: None,
        }
    }

    #[inline]
    fn slot(&self, x: u64) -> usize {
        (64 - (x ^ self.last).leading_zeros()) as usize
    }

    #[inline]
    fn push(&mut self, x: u64, v: u32) {
        debug_assert!(x >= self.last, "radix heap keys must not decrease");
        let b = self.slot(x);
        if let Some((i, m)) = &mut self.peek {
            if b < *i {
                self.peek = None;
            } else if b == *i && x < *m {
                *m = x;
            }
        }
        self.buckets[b].push((x, v));
    }

    /// The first non-empty bucket above 0 and its smallest key.
    fn next_bucket(&mut self) -> Option<(usize, u64)> {
        if self.peek.is_none() {
            let i = (1..65).find(|&i| !self.buckets[i].is_empty())?;
            let m = self.buckets[i]
                .iter()
                .map(|e| e.0)
                .min()
                .expect("non-empty");
            self.peek = Some((i, m));
        }
        self.peek
    }

    /// Makes bucket 0 hold the smallest key(s); false when the heap is empty.
    fn refill(&mut self) -> bool {
        if !self.buckets[0].is_empty() {
            return true;
        }
        let Some((i, m)) = self.next_bucket() else {
            return false;
        };
        self.peek = None;
        self.last = m;
        let mut items = std::mem::take(&mut self.buckets[i]);
        for &(x, v) in &items {
            let b = self.slot(x);
            self.buckets[b].push((x, v));
        }
        // every item agrees with the new `last` above bit i − 1, so all went to
        // lower buckets: give bucket i its allocation back for later refills
        debug_assert!(self.buckets[i].is_empty());
        items.clear();
        self.buckets[i] = items;
        true
    }

    /// Moves into `out` the smallest entry and every entry whose key (as an `f64`)
    /// is below `fl(smallest + gap)`; false when the heap is empty. The last popped
    /// key stays below that bound, so keys `≥ fl(smallest + gap)` may be pushed.
    fn pop_batch(&mut self, gap: f64, out: &mut Vec<(u64, u32)>) -> bool {
        out.clear();
        if !self.refill() {
            return false;
        }
        let bound = (f64::from_bits(self.last) + gap).to_bits();
        loop {
            out.append(&mut self.buckets[0]);
            match self.next_bucket() {
                Some((_, m)) if m < bound => {
                    self.refill();
                }
                _ => return true,
            }
        }
    }
}

fn components_of(uf: &mut UnionFind, n: usize) -> Components {
    let mut id = vec![u32::MAX; n];
    let mut labels = vec![0u32; n];
    let mut sizes = Vec::new();
    for i in 0..n {
        let r = uf.find(i as u32) as usize;
        if id[r] == u32::MAX {
            id[r] = sizes.len() as u32;
            sizes.push(0);
        }
        labels[i] = id[r];
        sizes[id[r] as usize] += 1;
    }
    Components {
        labels,
        count: sizes.len(),
        sizes,
    }
}

pub(crate) fn euclid(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The smallest `k ≤ max_k` whose symmetrised kNN graph over `codes` connects nodes
/// `a` and `b`, or `None`.
///
/// One kNN query with `max_k` neighbours; edges of rank 1, 2, … are merged into a
/// union-find one rank at a time (the rank-≤k edges are exactly the k-graph's).
///
/// # Errors
/// [`PlanningError::Index`] for nodes out of range; the errors of [`KnnIndex`].
pub fn smallest_connecting_k(
    codes: &Mat,
    a: usize,
    b: usize,
    max_k: usize,
) -> Result<Option<usize>> {
    let n = codes.rows;
    for x in [a, b] {
        if x >= n {
            return Err(PlanningError::Index {
                what: "codes".into(),
                index: x,
                len: n,
            });
        }
    }
    if a == b {
        return Ok(Some(1));
    }
    let kmax = max_k.min(n - 1);
    if kmax == 0 {
        return Ok(None);
    }
    let nb = KnnIndex::new(codes)?.query_self(kmax)?;
    let mut uf = UnionFind::new(n);
    for r in 0..kmax {
        for i in 0..n {
            uf.union(i as u32, nb.indices[i * kmax + r]);
        }
        if uf.find(a as u32) == uf.find(b as u32) {
            return Ok(Some(r + 1));
        }
    }
    Ok(None)
}

/// CSR of `G.maximum(G.T)` for the directed kNN lists `nb` (`n` rows): row `i` is
/// its own list ∪ the rows that list `i`, sorted by neighbour, each edge with its
/// distance (the same both ways). Each of `T` tasks owns a range of rows: it scans
/// all lists for edges into its range (a counting-sort transpose, sources ascending),
/// merges its rows, and the parts are copied into place in parallel.
fn symmetrise(nb: &Neighbors, n: usize) -> (Vec<usize>, Vec<u32>, Vec<f64>) {
    let tasks = rayon::current_num_threads().clamp(1, n.div_ceil(1024));
    let per = n.div_ceil(tasks);
    let parts: Vec<SymPart> = (0..tasks)
        .into_par_iter()
        .map(|c| {
            let (lo, hi) = ((c * per).min(n), ((c + 1) * per).min(n));
            let incoming = Incoming::of(nb, lo, hi);
            merge_rows(nb, lo, hi, &incoming)
        })
        .collect();
    concat_parts(&parts, n)
}

/// One task's merged rows: targets, weights, and the edge count of each row.
type SymPart = (Vec<u32>, Vec<f64>, Vec<u32>);

/// The edges into rows `lo..hi` of the kNN lists, grouped by target row (CSR,
/// sources ascending within a row).
struct Incoming {
    off: Vec<usize>,
    src: Vec<u32>,
    w: Vec<f64>,
}

impl Incoming {
    /// A counting-sort transpose of the lists restricted to targets `lo..hi`.
    fn of(nb: &Neighbors, lo: usize, hi: usize) -> Self {
        let k = nb.k;
        let mut in_off = vec![0usize; hi - lo + 1];
        for &j in &nb.indices {
            let j = j as usize;
            if j >= lo && j < hi {
                in_off[j - lo + 1] += 1;
            }
        }
        for r in 0..hi - lo {
            in_off[r + 1] += in_off[r];
        }
        let mut fill = in_off[..hi - lo].to_vec();
        let mut in_src = vec![0u32; in_off[hi - lo]];
        let mut in_w = vec![0.0f64; in_off[hi - lo]];
        for (e, (&j, &d)) in nb.indices.iter().zip(&nb.distances).enumerate() {
            let j = j as usize;
            if j >= lo && j < hi {
                let p = &mut fill[j - lo];
                in_src[*p] = (e / k) as u32;
                in_w[*p] = d;
                *p += 1;
            }
        }
        Self {
            off: in_off,
            src: in_src,
            w: in_w,
        }
    }
}

/// Rows `lo..hi` of the symmetric graph: row i = own list ∪ incoming, merged in
/// index order.
fn merge_rows(nb: &Neighbors, lo: usize, hi: usize, inc: &Incoming) -> SymPart {
    let k = nb.k;
    let mut t = Vec::with_capacity((hi - lo) * (k + k / 2 + 2));
    let mut w = Vec::with_capacity((hi - lo) * (k + k / 2 + 2));
    let mut cnt = Vec::with_capacity(hi - lo);
    let mut own: Vec<(u32, f64)> = Vec::with_capacity(k);
    for i in lo..hi {
        let (ii, dd) = nb.row(i);
        own.clear();
        own.extend(ii.iter().copied().zip(dd.iter().copied()));
        own.sort_unstable_by_key(|e| e.0);
        let r = inc.off[i - lo]..inc.off[i - lo + 1];
        let before = t.len();
        merge_row(&own, &inc.src[r.clone()], &inc.w[r], &mut t, &mut w);
        cnt.push((t.len() - before) as u32);
    }
    (t, w, cnt)
}

/// Appends to `t`, `w` the union of one row's own edges (sorted by target) and
/// its incoming edges `is`, `iw` (sorted by source), each neighbour once.
#[inline]
fn merge_row(own: &[(u32, f64)], is: &[u32], iw: &[f64], t: &mut Vec<u32>, w: &mut Vec<f64>) {
    let before = t.len();
    let (mut a, mut b) = (0, 0);
    while a < own.len() || b < is.len() {
        let take_own = b >= is.len() || (a < own.len() && own[a].0 <= is[b]);
        let (j, d) = if take_own {
            let e = own[a];
            a += 1;
            if b < is.len() && is[b] == e.0 {
                b += 1; // mutual edge: same distance both ways
            }
            e
        } else {
            b += 1;
            (is[b - 1], iw[b - 1])
        };
        if t.len() > before && *t.last().expect("non-empty") == j {
            continue; // duplicate neighbour (only with duplicate points)
        }
        t.push(j);
        w.push(d);
    }
}

/// The CSR of all rows from the tasks' parts (offsets, then targets and weights
/// copied into place in parallel).
fn concat_parts(parts: &[SymPart], n: usize) -> (Vec<usize>, Vec<u32>, Vec<f64>) {
    let mut offsets = huge_vec(1, 0usize);
    offsets.reserve_exact(n);
    for p in parts {
        for &c in &p.2 {
            offsets.push(offsets.last().expect("non-empty") + c as usize);
        }
    }
    let m = offsets[n];
    let mut targets = huge_vec(m, 0u32);
    let mut weights = huge_vec(m, 0.0f64);
    let mut slices = Vec::with_capacity(parts.len());
    let (mut tr, mut wr) = (&mut targets[..], &mut weights[..]);
    for p in parts {
        let (ta, tb) = tr.split_at_mut(p.0.len());
        let (wa, wb) = wr.split_at_mut(p.1.len());
        slices.push((ta, wa));
        (tr, wr) = (tb, wb);
    }
    slices
        .into_par_iter()
        .zip(parts.par_iter())
        .for_each(|((ts, ws), p)| {
            ts.copy_from_slice(&p.0);
            ws.copy_from_slice(&p.1);
        });
    (offsets, targets, weights)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn floyd_warshall(g: &KnnGraph) -> Vec<Vec<f64>> {
        let n = g.num_nodes();
        let mut d = vec![vec![f64::INFINITY; n]; n];
        for i in 0..n {
            d[i][i] = 0.0;
            let (ts, ws) = g.neighbors(i);
            for (&j, &w) in ts.iter().zip(ws) {
                d[i][j as usize] = d[i][j as usize].min(w);
            }
        }
        for m in 0..n {
            for i in 0..n {
                for j in 0..n {
                    let c = d[i][m] + d[m][j];
                    if c < d[i][j] {
                        d[i][j] = c;
                    }
                }
            }
        }
        d
    }

    fn path_cost(g: &KnnGraph, p: &[usize]) -> f64 {
        p.windows(2)
            .map(|w| {
                let (ts, ws) = g.neighbors(w[0]);
                ws[ts
                    .iter()
                    .position(|&t| t as usize == w[1])
                    .expect("path uses an edge")]
            })
            .sum()
    }

    #[test]
    fn dijkstra_and_astar_match_floyd_warshall() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..20 {
            let n = 5 + trial * 2;
            let pts = Mat::new(n, 2, (0..2 * n).map(|_| rng.random::<f64>()).collect()).unwrap();
            let k = 1 + trial % 3;
            let g = KnnGraph::build(
                &pts,
                &GraphConfig {
                    k,
                    ..Default::default()
                },
                None,
            )
            .unwrap();
            let fw = floyd_warshall(&g);
            for s in 0..n {
                let tree = g.shortest_path_tree(s).unwrap();
                for t in 0..n {
                    // the predecessor edge realises the distance exactly
                    let p = tree.pred[t];
                    if t == s || tree.dist[t].is_infinite() {
                        assert_eq!(p, u32::MAX);
                    } else {
                        let (ts, ws) = g.neighbors(p as usize);
                        let w = ws[ts.binary_search(&(t as u32)).unwrap()];
                        assert_eq!(tree.dist[p as usize] + w, tree.dist[t]);
                    }
                    assert!((tree.dist[t] - fw[s][t]).abs() < 1e-12 || tree.dist[t] == fw[s][t]);
                    match g.shortest_path(s, t) {
                        Ok(p) => {
                            assert!((p.cost - fw[s][t]).abs() < 1e-12, "trial {trial} {s}->{t}");
                            assert_eq!((p.nodes[0], *p.nodes.last().unwrap()), (s, t));
                            assert!((path_cost(&g, &p.nodes) - p.cost).abs() < 1e-12);
                            let a = g.astar_euclidean(&pts, s, t).unwrap();
                            assert!((a.cost - fw[s][t]).abs() < 1e-12);
                            assert!(a.settled <= p.settled);
                        }
                        Err(PlanningError::Disconnected { .. }) => assert!(fw[s][t].is_infinite()),
                        Err(e) => panic!("{e}"),
                    }
                }
            }
        }
    }

    /// The textbook loop: binary heap, one node at a time (the oracle of the batched
    /// radix-heap search).
    fn dijkstra_reference(g: &KnnGraph, s: usize) -> Vec<f64> {
        let mut dist = vec![f64::INFINITY; g.num_nodes()];
        let mut heap = BinaryHeap::new();
        dist[s] = 0.0;
        heap.push(HeapItem {
            key: 0.0,
            node: s as u32,
        });
        while let Some(HeapItem { key, node }) = heap.pop() {
            if key > dist[node as usize] {
                continue;
            }
            let (ts, ws) = g.neighbors(node as usize);
            for (&v, &w) in ts.iter().zip(ws) {
                if key + w < dist[v as usize] {
                    dist[v as usize] = key + w;
                    heap.push(HeapItem {
                        key: key + w,
                        node: v,
                    });
                }
            }
        }
        dist
    }

    /// Distances bit-equal to the reference loop; every predecessor edge realises
    /// its node's distance exactly.
    fn check_tree(g: &KnnGraph, s: usize, what: &str) {
        let want = dijkstra_reference(g, s);
        let tree = g.shortest_path_tree(s).unwrap();
        for (t, (&d, &w)) in tree.dist.iter().zip(&want).enumerate() {
            assert_eq!(d.to_bits(), w.to_bits(), "{what}: dist[{t}]");
            let p = tree.pred[t];
            if t == s || d.is_infinite() {
                assert_eq!(p, u32::MAX, "{what}: pred[{t}]");
            } else {
                let (ts, ws) = g.neighbors(p as usize);
                let e = ts.binary_search(&(t as u32)).expect("pred is a neighbour");
                assert_eq!(tree.dist[p as usize] + ws[e], d, "{what}: pred[{t}]");
            }
        }
    }

    #[test]
    fn batched_dijkstra_equals_the_textbook_loop() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        // large kNN graphs (big batches), with duplicated points (zero-weight
        // edges: batches of one) and a disconnected part
        for (n, d, dups) in [(4000usize, 4usize, 0usize), (3000, 2, 300), (2500, 3, 2500)] {
            let mut pts: Vec<f64> = (0..d * n).map(|_| rng.random::<f64>()).collect();
            for i in 0..dups {
                let j = rng.random_range(0..n);
                let (a, b) = (i % n, j);
                for c in 0..d {
                    pts[a * d + c] = pts[b * d + c];
                }
            }
            let g = KnnGraph::build(&Mat::new(n, d, pts).unwrap(), &GraphConfig::default(), None)
                .unwrap();
            for s in [0, n / 2, n - 1] {
                check_tree(&g, s, &format!("knn n={n} d={d} dups={dups} s={s}"));
            }
        }
        // small integer weights: many exactly equal keys
        let n = 3000;
        let edges: Vec<(usize, usize, f64)> = (0..4 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                (a, b, rng.random_range(1..4) as f64)
            })
            .chain((0..n - 1).map(|i| (i, i + 1, 3.0)))
            .collect();
        let g = KnnGraph::from_edges(n + 5, &edges).unwrap();
        for s in [0, 1234, n + 2] {
            check_tree(&g, s, &format!("integer weights s={s}"));
        }
    }

    #[test]
    fn graph_is_the_symmetrised_knn_graph() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 200;
        let pts = Mat::new(n, 3, (0..3 * n).map(|_| rng.random::<f64>()).collect()).unwrap();
        let g = KnnGraph::build(
            &pts,
            &GraphConfig {
                k: 4,
                ..Default::default()
            },
            None,
        )
        .unwrap();
        let nb = KnnIndex::new(&pts).unwrap().query_self(4).unwrap();
        let mut want = std::collections::BTreeSet::new();
        for i in 0..n {
            for &j in nb.row(i).0 {
                want.insert((i.min(j as usize), i.max(j as usize)));
            }
        }
        let mut got = std::collections::BTreeSet::new();
        for i in 0..n {
            let (ts, ws) = g.neighbors(i);
            for (&j, &w) in ts.iter().zip(ws) {
                assert!((w - euclid(pts.row(i), pts.row(j as usize))).abs() < 1e-15);
                got.insert((i.min(j as usize), i.max(j as usize)));
            }
        }
        assert_eq!(got, want);
        assert_eq!(g.num_edges(), want.len());
    }

    #[test]
    fn csr_equals_a_naive_maximum_of_g_and_its_transpose() {
        // several row-range tasks (n > 1024 per task), lattice points with duplicates
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &(n, d, k) in &[(5000usize, 2usize, 12usize), (3000, 4, 7)] {
            let pts = Mat::new(
                n,
                d,
                (0..n * d)
                    .map(|_| f64::from(rng.random_range(0..30u8)))
                    .collect(),
            )
            .unwrap();
            let nb = KnnIndex::new(&pts).unwrap().query_self(k).unwrap();
            let g = KnnGraph::from_neighbors(
                &pts,
                &nb,
                &GraphConfig {
                    k,
                    ..Default::default()
                },
                None,
            )
            .unwrap();
            // G.maximum(G.T) with a map: entry (i, j) = max of the directed weights
            let mut m = std::collections::BTreeMap::<(u32, u32), f64>::new();
            for i in 0..n {
                let (ii, dd) = nb.row(i);
                for (&j, &w) in ii.iter().zip(dd) {
                    for key in [(i as u32, j), (j, i as u32)] {
                        let e = m.entry(key).or_insert(w);
                        *e = e.max(w);
                    }
                }
            }
            let mut offsets = vec![0usize];
            let (mut targets, mut weights) = (Vec::new(), Vec::new());
            let mut it = m.iter().peekable();
            for i in 0..n as u32 {
                while let Some((&(a, b), &w)) = it.peek() {
                    if a != i {
                        break;
                    }
                    targets.push(b);
                    weights.push(w);
                    it.next();
                }
                offsets.push(targets.len());
            }
            assert_eq!(g.offsets, offsets, "n={n}");
            assert_eq!(g.targets, targets, "n={n}");
            assert_eq!(g.weights, weights, "n={n}");
        }
    }

    #[test]
    fn disconnected_clusters_report_the_connecting_k() {
        // two clusters of 5 points far apart: k ≤ 4 keeps them apart, k = 5 joins them
        let mut rows = Vec::new();
        for c in 0..2 {
            for i in 0..5 {
                rows.push(vec![c as f64 * 100.0 + i as f64 * 0.1, 0.0]);
            }
        }
        let pts = Mat::from_rows(&rows);
        let g = KnnGraph::build(
            &pts,
            &GraphConfig {
                k: 3,
                ..Default::default()
            },
            None,
        )
        .unwrap();
        assert_eq!(g.components().count, 2);
        assert_eq!(g.components().sizes, vec![5, 5]);
        assert!(matches!(
            g.shortest_path(0, 9),
            Err(PlanningError::Disconnected { .. })
        ));
        assert_eq!(smallest_connecting_k(&pts, 0, 9, 9).unwrap(), Some(5));
        assert_eq!(smallest_connecting_k(&pts, 0, 9, 4).unwrap(), None);
        // oracle: the first k whose graph has a path
        for (a, b) in [(0, 3), (2, 7), (4, 5)] {
            let first = (1..10).find(|&k| {
                let g = KnnGraph::build(
                    &pts,
                    &GraphConfig {
                        k,
                        ..Default::default()
                    },
                    None,
                )
                .unwrap();
                g.shortest_path(a, b).is_ok()
            });
            assert_eq!(smallest_connecting_k(&pts, a, b, 9).unwrap(), first);
        }
    }

    #[test]
    fn set_search_matches_single_pair_search() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let n = 60;
        let pts = Mat::new(n, 2, (0..2 * n).map(|_| rng.random::<f64>()).collect()).unwrap();
        let g = KnnGraph::build(
            &pts,
            &GraphConfig {
                k: 4,
                ..Default::default()
            },
            None,
        )
        .unwrap();
        let fw = floyd_warshall(&g);
        let (src, dst) = ([(0, 0.5), (7, 0.1), (9, 0.3)], [(30, 0.2), (41, 0.0)]);
        let p = g.shortest_path_between(&src, &dst).unwrap();
        let want = src
            .iter()
            .flat_map(|&(s, ws)| dst.iter().map(move |&(t, wt)| (s, t, ws + wt)))
            .map(|(s, t, w)| w + fw[s][t])
            .fold(f64::INFINITY, f64::min);
        assert!((p.cost - want).abs() < 1e-12);
        let (s0, t0) = (p.nodes[0], *p.nodes.last().unwrap());
        let ws = src.iter().find(|e| e.0 == s0).unwrap().1;
        let wt = dst.iter().find(|e| e.0 == t0).unwrap().1;
        assert!((path_cost(&g, &p.nodes) + ws + wt - p.cost).abs() < 1e-12);
    }

    #[test]
    fn from_edges_checks_input() {
        assert!(KnnGraph::from_edges(3, &[(0, 3, 1.0)]).is_err());
        assert!(KnnGraph::from_edges(3, &[(0, 1, -1.0)]).is_err());
        let g = KnnGraph::from_edges(3, &[(0, 1, 2.0), (1, 0, 1.0), (1, 2, 1.0)]).unwrap();
        assert_eq!(g.shortest_path(0, 2).unwrap().cost, 2.0);
        assert!(g.shortest_path(0, 3).is_err());
    }
}
