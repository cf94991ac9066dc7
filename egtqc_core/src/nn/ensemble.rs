//! Ensembles of identically shaped ReLU MLPs that share one input.
//!
//! TQC evaluates N critics on the same (state, action) batch, and the actor is an ensemble of
//! one. Parameters of all members sit in one flat buffer ordered layer by layer and, inside a
//! layer, member by member: the first-layer weights of every member then form one
//! `(N·h1) × in` matrix, so the first layer of the whole ensemble is a single GEMM. Deeper layers
//! read their member's column block of a shared `B × (N·h)` activation buffer in place.
//! Weights are stored `(out, in)` row-major, PyTorch's `nn.Linear` layout, so checkpoints load
//! into PyTorch unchanged.

use std::ops::Range;

use num_traits::Float;

use super::matmul::{matmul, Element, View, ViewMut};
use crate::rng::Rng;

/// Layer sizes of every member: `sizes = [input, hidden.., output]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EnsembleShape {
    members: usize,
    sizes: Vec<usize>,
}

impl EnsembleShape {
    /// `members` networks with the given layer sizes (at least input and output).
    pub fn new(members: usize, sizes: Vec<usize>) -> Self {
        assert!(members > 0, "an ensemble needs at least one member");
        assert!(
            sizes.len() >= 2,
            "a network needs an input and an output size"
        );
        assert!(sizes.iter().all(|&s| s > 0), "layer sizes must be positive");
        Self { members, sizes }
    }

    /// Number of member networks.
    pub fn members(&self) -> usize {
        self.members
    }

    /// `[input, hidden.., output]`.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of linear layers per member.
    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Input width (shared by all members).
    pub fn input(&self) -> usize {
        self.sizes[0]
    }

    /// Output width of one member.
    pub fn output(&self) -> usize {
        *self.sizes.last().expect("shape has sizes")
    }

    fn layer_start(&self, layer: usize) -> usize {
        (0..layer)
            .map(|l| self.members * (self.sizes[l] * self.sizes[l + 1] + self.sizes[l + 1]))
            .sum()
    }

    /// Weights of every member in `layer`, as one `(members·out) × in` row-major block.
    pub fn stacked_weight_range(&self, layer: usize) -> Range<usize> {
        let start = self.layer_start(layer);
        start..start + self.members * self.sizes[layer] * self.sizes[layer + 1]
    }

    /// `(out, in)` weight matrix of one member's layer.
    pub fn weight_range(&self, layer: usize, member: usize) -> Range<usize> {
        let per = self.sizes[layer] * self.sizes[layer + 1];
        let start = self.stacked_weight_range(layer).start + member * per;
        start..start + per
    }

    /// Biases of every member in `layer`, member after member.
    pub fn stacked_bias_range(&self, layer: usize) -> Range<usize> {
        let start = self.stacked_weight_range(layer).end;
        start..start + self.members * self.sizes[layer + 1]
    }

    /// Bias vector of one member's layer.
    pub fn bias_range(&self, layer: usize, member: usize) -> Range<usize> {
        let out = self.sizes[layer + 1];
        let start = self.stacked_bias_range(layer).start + member * out;
        start..start + out
    }

    /// Total parameter count of the ensemble.
    pub fn param_count(&self) -> usize {
        self.layer_start(self.layers())
    }

    /// Multiply-adds of one forward pass over `rows` inputs.
    pub fn forward_macs(&self, rows: usize) -> usize {
        (0..self.layers())
            .map(|l| rows * self.members * self.sizes[l] * self.sizes[l + 1])
            .sum()
    }
}

/// Activations and gradients of one batch through an ensemble, allocated once.
///
/// A workspace belongs to one in-flight pass: the learner keeps one per pass whose cache must
/// survive until its backward step (for example the actor's pass at `s`, alive across the
/// critic update).
#[derive(Clone, Debug)]
pub struct Workspace<T> {
    capacity: usize,
    input: Vec<T>,
    /// Post-activation output of each layer (pre-activation for the last): `rows × (N·size)`.
    outs: Vec<Vec<T>>,
    /// Gradient w.r.t. each layer's pre-activation, same layout as `outs`.
    grads: Vec<Vec<T>>,
    input_grad: Vec<T>,
    rows: usize,
}

impl<T: Float> Workspace<T> {
    /// Buffers for up to `capacity` rows.
    pub fn new(shape: &EnsembleShape, capacity: usize) -> Self {
        let n = shape.members();
        let per_layer = |l: usize| vec![T::zero(); capacity * n * shape.sizes()[l + 1]];
        Self {
            capacity,
            input: vec![T::zero(); capacity * shape.input()],
            outs: (0..shape.layers()).map(per_layer).collect(),
            grads: (0..shape.layers()).map(per_layer).collect(),
            input_grad: vec![T::zero(); capacity * shape.input()],
            rows: 0,
        }
    }

    /// Row capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of rows of the last forward pass.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The input buffer (`capacity × input`, row-major); fill the first rows before `forward`.
    pub fn input_mut(&mut self) -> &mut [T] {
        &mut self.input
    }

    /// The ensemble output of the last forward pass: `rows × (members·output)`, member-major
    /// inside a row.
    pub fn output(&self) -> &[T] {
        let last = self.outs.last().expect("at least one layer");
        &last[..self.rows * (last.len() / self.capacity)]
    }

    /// Where the caller writes d(loss)/d(output) before `backward`, same layout as `output`.
    pub fn output_grad_mut(&mut self) -> &mut [T] {
        let rows = self.rows;
        let last = self.grads.last_mut().expect("at least one layer");
        let width = last.len() / self.capacity;
        &mut last[..rows * width]
    }

    /// d(loss)/d(input) after a `backward` that asked for it.
    pub fn input_grad(&self) -> &[T] {
        &self.input_grad[..self.rows * (self.input.len() / self.capacity)]
    }
}

/// An ensemble of MLPs: shape plus its flat parameter buffer.
#[derive(Clone, Debug)]
pub struct Ensemble<T> {
    shape: EnsembleShape,
    params: Vec<T>,
}

impl<T: Element> Ensemble<T> {
    /// PyTorch's default `nn.Linear` initialisation: weights and biases ~ U(±1/√fan_in).
    pub fn init(shape: EnsembleShape, rng: &mut Rng) -> Self {
        let mut params = vec![T::zero(); shape.param_count()];
        for l in 0..shape.layers() {
            let bound = 1.0 / (shape.sizes()[l] as f64).sqrt();
            for r in [shape.stacked_weight_range(l), shape.stacked_bias_range(l)] {
                for p in &mut params[r] {
                    *p = T::from(rng.uniform_range(-bound, bound)).expect("finite");
                }
            }
        }
        Self { shape, params }
    }

    /// An ensemble with the given parameters. Panics if the count does not match the shape.
    pub fn from_params(shape: EnsembleShape, params: Vec<T>) -> Self {
        assert_eq!(
            params.len(),
            shape.param_count(),
            "parameter count mismatch"
        );
        Self { shape, params }
    }

    /// The shape.
    pub fn shape(&self) -> &EnsembleShape {
        &self.shape
    }

    /// Flat parameters (layout: see the module docs).
    pub fn params(&self) -> &[T] {
        &self.params
    }

    /// Mutable flat parameters.
    pub fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }

    /// Runs `rows` inputs (already in `ws.input_mut()`) through every member.
    pub fn forward(&self, ws: &mut Workspace<T>, rows: usize) {
        assert!(rows <= ws.capacity, "batch larger than the workspace");
        ws.rows = rows;
        let shape = &self.shape;
        let n = shape.members();
        let sizes = shape.sizes();
        let last = shape.layers() - 1;
        for l in 0..shape.layers() {
            let (fan_in, fan_out) = (sizes[l], sizes[l + 1]);
            let width = n * fan_out;
            let (before, rest) = ws.outs.split_at_mut(l);
            let out = &mut rest[0];
            if l == 0 {
                // One product for all members: X (rows × in) · W_allᵀ (in × N·out).
                let w = View::row_major(&self.params[shape.stacked_weight_range(0)], width, fan_in);
                let x = View::row_major(&ws.input, rows, fan_in);
                matmul(ViewMut::row_major(out, rows, width), x, w.t(), false);
            } else {
                let prev = &before[l - 1];
                let prev_width = n * fan_in;
                for c in 0..n {
                    let w =
                        View::row_major(&self.params[shape.weight_range(l, c)], fan_out, fan_in);
                    let x = View::new(&prev[c * fan_in..], rows, fan_in, prev_width, 1);
                    let y = ViewMut::new(&mut out[c * fan_out..], rows, fan_out, width, 1);
                    matmul(y, x, w.t(), false);
                }
            }
            let bias = &self.params[shape.stacked_bias_range(l)];
            for row in out[..rows * width].chunks_exact_mut(width) {
                if l == last {
                    for (y, &b) in row.iter_mut().zip(bias) {
                        *y = *y + b;
                    }
                } else {
                    for (y, &b) in row.iter_mut().zip(bias) {
                        *y = (*y + b).max(T::zero());
                    }
                }
            }
        }
    }

    /// Back-propagates the gradient in `ws.output_grad_mut()` through the last forward pass.
    ///
    /// `weight_grads`, when given, receives d(loss)/d(params) (overwritten, same layout as
    /// `params`); passes that only need the input gradient (the actor's loss through the critics)
    /// skip those products. `input_grad` asks for d(loss)/d(input) in `ws.input_grad()`.
    pub fn backward(
        &self,
        ws: &mut Workspace<T>,
        mut weight_grads: Option<&mut [T]>,
        input_grad: bool,
    ) {
        let rows = ws.rows;
        let shape = &self.shape;
        let n = shape.members();
        let sizes = shape.sizes();
        if let Some(g) = weight_grads.as_deref() {
            assert_eq!(g.len(), self.params.len(), "gradient buffer size mismatch");
        }
        for l in (0..shape.layers()).rev() {
            let (fan_in, fan_out) = (sizes[l], sizes[l + 1]);
            let width = n * fan_out;
            let (grads_before, grads_rest) = ws.grads.split_at_mut(l);
            let dpre = &grads_rest[0][..rows * width];
            if let Some(g) = weight_grads.as_deref_mut() {
                // Bias: column sums of d(pre-activation).
                let db = &mut g[shape.stacked_bias_range(l)];
                db.iter_mut().for_each(|v| *v = T::zero());
                for row in dpre.chunks_exact(width) {
                    for (d, &x) in db.iter_mut().zip(row) {
                        *d = *d + x;
                    }
                }
                let dy = View::row_major(dpre, rows, width);
                if l == 0 {
                    let x = View::row_major(&ws.input, rows, fan_in);
                    let dw = &mut g[shape.stacked_weight_range(0)];
                    matmul(ViewMut::row_major(dw, width, fan_in), dy.t(), x, false);
                } else {
                    let prev = &ws.outs[l - 1];
                    for c in 0..n {
                        let dyc = View::new(&dpre[c * fan_out..], rows, fan_out, width, 1);
                        let xc = View::new(&prev[c * fan_in..], rows, fan_in, n * fan_in, 1);
                        let dw = &mut g[shape.weight_range(l, c)];
                        matmul(ViewMut::row_major(dw, fan_out, fan_in), dyc.t(), xc, false);
                    }
                }
            }
            if l == 0 {
                if input_grad {
                    // Sum over members in one product: dY (rows × N·out) · W_all (N·out × in).
                    let w =
                        View::row_major(&self.params[shape.stacked_weight_range(0)], width, fan_in);
                    let dy = View::row_major(dpre, rows, width);
                    matmul(
                        ViewMut::row_major(&mut ws.input_grad, rows, fan_in),
                        dy,
                        w,
                        false,
                    );
                }
                continue;
            }
            let prev_width = n * fan_in;
            let dprev = &mut grads_before[l - 1];
            for c in 0..n {
                let w = View::row_major(&self.params[shape.weight_range(l, c)], fan_out, fan_in);
                let dyc = View::new(&dpre[c * fan_out..], rows, fan_out, width, 1);
                let dx = ViewMut::new(&mut dprev[c * fan_in..], rows, fan_in, prev_width, 1);
                matmul(dx, dyc, w, false);
            }
            // ReLU: the gradient passes where the activation was positive.
            let act = &ws.outs[l - 1][..rows * prev_width];
            for (d, &a) in dprev[..rows * prev_width].iter_mut().zip(act) {
                // An unconditional select (not a conditional store) so the loop vectorises.
                *d = if a > T::zero() { *d } else { T::zero() };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loss_and_grads(
        net: &Ensemble<f64>,
        ws: &mut Workspace<f64>,
        x: &[f64],
        rows: usize,
        probe: &[f64],
    ) -> f64 {
        ws.input_mut()[..x.len()].copy_from_slice(x);
        net.forward(ws, rows);
        // A fixed random linear functional of the output makes every output matter.
        ws.output().iter().zip(probe).map(|(y, p)| y * p).sum()
    }

    #[test]
    fn layout_ranges_tile_the_buffer() {
        let s = EnsembleShape::new(3, vec![4, 5, 2]);
        let mut covered = vec![0u8; s.param_count()];
        for l in 0..s.layers() {
            for c in 0..3 {
                for i in s.weight_range(l, c).chain(s.bias_range(l, c)) {
                    covered[i] += 1;
                }
            }
        }
        assert!(covered.iter().all(|&c| c == 1));
        assert_eq!(s.param_count(), 3 * (4 * 5 + 5 + 5 * 2 + 2));
    }

    #[test]
    fn members_are_independent_networks() {
        let mut rng = Rng::seed_from_u64(1);
        let shape = EnsembleShape::new(2, vec![3, 4, 4, 2]);
        let net: Ensemble<f64> = Ensemble::init(shape.clone(), &mut rng);
        let x: Vec<f64> = (0..5 * 3).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut ws = Workspace::new(&shape, 5);
        ws.input_mut()[..15].copy_from_slice(&x);
        net.forward(&mut ws, 5);
        // Recompute member 1 by hand, layer by layer.
        for r in 0..5 {
            let mut h: Vec<f64> = x[r * 3..r * 3 + 3].to_vec();
            for l in 0..3 {
                let (fi, fo) = (shape.sizes()[l], shape.sizes()[l + 1]);
                let w = &net.params()[shape.weight_range(l, 1)];
                let b = &net.params()[shape.bias_range(l, 1)];
                h = (0..fo)
                    .map(|o| {
                        let z = b[o] + (0..fi).map(|i| w[o * fi + i] * h[i]).sum::<f64>();
                        if l < 2 {
                            z.max(0.0)
                        } else {
                            z
                        }
                    })
                    .collect();
            }
            let got = &ws.output()[r * 4 + 2..r * 4 + 4];
            for (g, w) in got.iter().zip(&h) {
                assert!((g - w).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn gradients_match_central_differences_in_f64() {
        let mut rng = Rng::seed_from_u64(2);
        let shape = EnsembleShape::new(3, vec![4, 6, 5, 3]);
        let mut net: Ensemble<f64> = Ensemble::init(shape.clone(), &mut rng);
        let rows = 7;
        let x: Vec<f64> = (0..rows * 4).map(|_| rng.normal()).collect();
        let probe: Vec<f64> = (0..rows * 9).map(|_| rng.normal()).collect();
        let mut ws = Workspace::new(&shape, rows);
        loss_and_grads(&net, &mut ws, &x, rows, &probe);
        ws.output_grad_mut().copy_from_slice(&probe);
        let mut grads = vec![0.0; shape.param_count()];
        net.backward(&mut ws, Some(&mut grads), true);
        let input_grad = ws.input_grad().to_vec();

        let h = 1e-6;
        for (i, &g) in grads.iter().enumerate() {
            let p = net.params()[i];
            net.params_mut()[i] = p + h;
            let up = loss_and_grads(&net, &mut ws, &x, rows, &probe);
            net.params_mut()[i] = p - h;
            let down = loss_and_grads(&net, &mut ws, &x, rows, &probe);
            net.params_mut()[i] = p;
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - g).abs() <= 1e-6 * (1.0 + fd.abs()),
                "param {i}: fd {fd} vs {g}"
            );
        }
        for i in 0..rows * 4 {
            let mut xp = x.clone();
            xp[i] += h;
            let up = loss_and_grads(&net, &mut ws, &xp, rows, &probe);
            xp[i] -= 2.0 * h;
            let down = loss_and_grads(&net, &mut ws, &xp, rows, &probe);
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - input_grad[i]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "input {i}"
            );
        }
    }
}
