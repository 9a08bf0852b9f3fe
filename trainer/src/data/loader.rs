//! Batches for training and evaluation, prepared on a background thread so that the
//! data never stalls the network.
//!
//! Training batches: per epoch a shuffled order from `(seed, epoch)` and per sample a
//! random crop from `(crop seed, epoch, sample)`, so the batches of an epoch are the same whatever the timing (exact
//! resume depends on it); views ImageNet-normalised. Evaluation batches: one full image,
//! normalised and zero-padded on top and right to a multiple of 16.

use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use autograd::ndarray::{stack, Array2, Array3, Array4, Axis};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::augment::Augment;
use super::dataset::{crop3, normalise, pad_to, Dataset};
use super::DataError;

/// A batch: `left, right [B, 3, H, W]` (normalised), `disp [B, H, W]` (0 invalid).
pub struct Batch {
    pub left: Array4<f32>,
    pub right: Array4<f32>,
    pub disp: Array3<f32>,
    pub names: Vec<String>,
    /// Evaluation only: the (top, right) padding to crop predictions back.
    pub pad: (usize, usize),
}

/// The epoch's order of the samples.
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)));
    order
}

/// A random `h x w` crop of sample `i` in `epoch`, augmented as `aug` says, normalised.
pub fn train_sample(
    ds: &Dataset,
    i: usize,
    (h, w): (usize, usize),
    seed: u64,
    epoch: usize,
    aug: &Augment,
) -> Result<(Array3<f32>, Array3<f32>, Array2<f32>, String), DataError> {
    let s = ds.get(i)?;
    let (_, ih, iw) = s.left.dim();
    if ih < h || iw < w {
        return Err(DataError::format(
            std::path::Path::new(&s.name),
            format!("image {ih}x{iw} is smaller than the crop {h}x{w}"),
        ));
    }
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ ((epoch as u64) << 32) ^ (i as u64).wrapping_mul(0x5851_F42D_4C95_7F2D));
    if !aug.is_none() {
        let (l, r, d) = super::augment::crop((&s.left, &s.right, &s.disp), (h, w), aug, &mut rng);
        return Ok((normalise(&l), normalise(&r), d, s.name));
    }
    let (y0, x0) = (rng.random_range(0..=ih - h), rng.random_range(0..=iw - w));
    let d = s.disp.slice(autograd::ndarray::s![y0..y0 + h, x0..x0 + w]).to_owned();
    Ok((normalise(&crop3(&s.left, y0, x0, h, w)), normalise(&crop3(&s.right, y0, x0, h, w)), d, s.name))
}

fn assemble(items: Vec<(Array3<f32>, Array3<f32>, Array2<f32>, String)>, pad: (usize, usize)) -> Batch {
    let views = |k: usize| {
        let v: Vec<_> = items.iter().map(|it| if k == 0 { it.0.view() } else { it.1.view() }).collect();
        stack(Axis(0), &v).expect("equal crops")
    };
    let d: Vec<_> = items.iter().map(|it| it.2.view()).collect();
    Batch {
        left: views(0),
        right: views(1),
        disp: stack(Axis(0), &d).expect("equal crops"),
        names: items.iter().map(|it| it.3.clone()).collect(),
        pad,
    }
}

/// The training batches of one epoch, in order (the last one may be smaller). The
/// iterator owns the dataset, so it can run on the loader thread. `seeds` is
/// `(order seed, crop seed)`: the crops of sample `i` in `epoch` depend on the second alone.
pub fn train_batches(
    ds: Dataset,
    batch: usize,
    crop: (usize, usize),
    seeds: (u64, u64),
    epoch: usize,
) -> impl Iterator<Item = Result<Batch, DataError>> + Send + 'static {
    train_batches_with(ds, batch, crop, seeds, epoch, Augment::NONE)
}

/// [`train_batches`] with augmentation (drawn from the crop seed as well).
pub fn train_batches_with(
    ds: Dataset,
    batch: usize,
    crop: (usize, usize),
    seeds: (u64, u64),
    epoch: usize,
    aug: Augment,
) -> impl Iterator<Item = Result<Batch, DataError>> + Send + 'static {
    let (seed, crop_seed) = seeds;
    let order = epoch_order(ds.len(), seed, epoch);
    let chunks: Vec<Vec<usize>> = order.chunks(batch.max(1)).map(|c| c.to_vec()).collect();
    chunks.into_iter().map(move |idx| {
        let items =
            idx.iter().map(|&i| train_sample(&ds, i, crop, crop_seed, epoch, &aug)).collect::<Result<Vec<_>, _>>()?;
        Ok(assemble(items, (0, 0)))
    })
}

/// The evaluation batch of sample `i`: the full image, padded (top and right) by the
/// network's rule `(multiple, min_width)` ([`models::Network::pad_rule`]: multiples of 16
/// for most, 32 for PCW-Net).
pub fn eval_batch(ds: &Dataset, i: usize, rule: (usize, usize)) -> Result<Batch, DataError> {
    let s = ds.get(i)?;
    let (l, top, right) = pad_to(&normalise(&s.left), rule);
    let (r, _, _) = pad_to(&normalise(&s.right), rule);
    Ok(assemble(vec![(l, r, s.disp, s.name)], (top, right)))
}

/// The evaluation batch that starts at sample `i`: up to `n` consecutive samples of one
/// size (a sample of another size starts the next batch).
pub fn eval_batch_of(ds: &Dataset, i: usize, n: usize, rule: (usize, usize)) -> Result<Batch, DataError> {
    let first = eval_batch(ds, i, rule)?;
    if n <= 1 {
        return Ok(first);
    }
    let mut items = vec![unbatch(first)];
    for j in i + 1..(i + n).min(ds.len()) {
        let b = eval_batch(ds, j, rule)?;
        if b.left.dim() != (1, items[0].0.dim().0, items[0].0.dim().1, items[0].0.dim().2) || b.pad != items[0].4 {
            break;
        }
        items.push(unbatch(b));
    }
    let pad = items[0].4;
    Ok(assemble(items.into_iter().map(|(l, r, d, name, _)| (l, r, d, name)).collect(), pad))
}

/// A batch of one as its parts.
fn unbatch(b: Batch) -> (Array3<f32>, Array3<f32>, Array2<f32>, String, (usize, usize)) {
    let take3 = |a: autograd::ndarray::Array4<f32>| a.index_axis_move(Axis(0), 0);
    let disp = b.disp.index_axis_move(Axis(0), 0);
    let name = b.names.into_iter().next().expect("one sample");
    (take3(b.left), take3(b.right), disp, name, b.pad)
}

/// Runs an iterator of batches on a background thread, `prefetch` batches ahead, and
/// keeps count of how long the consumer waited.
pub struct Prefetch {
    rx: Receiver<Result<Batch, DataError>>,
    handle: Option<JoinHandle<()>>,
    waited: Duration,
}

impl Prefetch {
    pub fn new(
        prefetch: usize,
        make: impl FnOnce() -> Box<dyn Iterator<Item = Result<Batch, DataError>>> + Send + 'static,
    ) -> Self {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let handle = std::thread::spawn(move || {
            for b in make() {
                if tx.send(b).is_err() {
                    break;
                }
            }
        });
        Prefetch { rx, handle: Some(handle), waited: Duration::ZERO }
    }

    /// Time spent waiting for a batch so far.
    pub fn waited(&self) -> Duration {
        self.waited
    }
}

impl Iterator for Prefetch {
    type Item = Result<Batch, DataError>;
    fn next(&mut self) -> Option<Self::Item> {
        let t = Instant::now();
        let b = self.rx.recv().ok();
        self.waited += t.elapsed();
        b
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // unblock the producer, then wait for it
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
