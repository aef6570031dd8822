//! Fitting a [`Net`] with Adam on minibatches, a held-out validation split, early stopping
//! with the best weights kept: on the CPU through bco's kernel ([`crate::cpu_fit`]), on other
//! devices through burn's autodiff ([`BurnMlp`]).

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, activation};
use rand::SeedableRng;
use rand::seq::SliceRandom;

use crate::burn_mlp::{BurnMlp, read, tensor2};
use crate::config::{EpochProgress, FitReport, MIN_SAMPLES_FOR_VALIDATION, NetConfig, Targets};
use crate::consistency::{Consistency, Unlabeled};
use crate::cpu_fit::{CpuMlp, Loss};
use crate::error::check_finite;
use crate::init::{init_layers, layer_dims};
use crate::mlp::{Activation, Dense, Head, Net, Standardizer};
use crate::pool::FitPool;
use crate::{NnError, select_device};
use bco_envs::EnvRng;

/// Sum over the samples of the per-sample loss: cross-entropy of the logits against one-hot
/// rows, or the mean over the outputs of the squared error.
fn loss_sum(out: Tensor<2>, y: Tensor<2>, discrete: bool) -> Tensor<1> {
    if discrete {
        (activation::log_softmax(out, 1) * y).sum().neg()
    } else {
        mse_sum(out, y)
    }
}

/// Sum over the rows of the mean over the outputs of the squared difference.
fn mse_sum(out: Tensor<2>, y: Tensor<2>) -> Tensor<1> {
    let [_, dim] = y.dims();
    let d = out - y;
    (d.clone() * d).sum().div_scalar(dim as f32)
}

/// The value of a one-element tensor (NaN if it has none).
fn scalar(t: Tensor<1>) -> Result<f64, NnError> {
    Ok(read(t)?.first().copied().unwrap_or(f32::NAN) as f64)
}

fn check_data(inputs: &[f32], in_dim: usize, targets: &Targets) -> Result<usize, NnError> {
    if in_dim == 0 {
        return Err(NnError::ZeroInputDim);
    }
    if !inputs.len().is_multiple_of(in_dim) {
        return Err(NnError::InputLength {
            len: inputs.len(),
            in_dim,
        });
    }
    let n = inputs.len() / in_dim;
    if n == 0 {
        return Err(NnError::EmptyData);
    }
    let m = targets.samples()?;
    if m != n {
        return Err(NnError::TargetCount {
            inputs: n,
            targets: m,
        });
    }
    check_finite("input", inputs, in_dim)?;
    match targets {
        Targets::Discrete { n: classes, labels } => {
            if let Some(s) = labels.iter().position(|&l| l >= *classes) {
                return Err(NnError::LabelOutOfRange {
                    sample: s,
                    label: labels[s],
                    n: *classes,
                });
            }
        }
        Targets::Continuous { dim, values, .. } => check_finite("target", values, *dim)?,
    }
    Ok(n)
}

/// Gather rows `idx` of `x` (`[rows][dim]`) into a tensor `[idx.len()][dim]`.
fn gather(x: &[f32], dim: usize, idx: &[usize], device: &Device) -> Tensor<2> {
    let v = idx.iter().flat_map(|&i| &x[i * dim..(i + 1) * dim]);
    tensor2(v.copied().collect(), idx.len(), dim, device)
}

/// Rows per forward pass when computing the validation loss.
const VAL_CHUNK: usize = 4096;

impl Net {
    /// Train a network on `inputs` (`[samples][in_dim]`) and `targets`.
    ///
    /// Inputs are standardized with the mean and std of the training split (or, on a warm
    /// start, `init`'s standardizer, unchanged). With a validation split (see
    /// [`NetConfig::validation_fraction`]) the returned weights are those of the lowest
    /// validation loss, counting the initial weights as epoch 0; without one, the last.
    ///
    /// `init = Some(prev)` warm-starts from `prev`'s weights and standardizer: it must have
    /// this `in_dim`, `cfg.hidden` and the targets' kind and size (a continuous head takes the
    /// bounds of `targets`). The optimizer state starts afresh.
    ///
    /// Deterministic given `rng`; see the [module documentation](super) for what is drawn.
    pub fn fit(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        rng: &mut EnvRng,
    ) -> Result<(Net, FitReport), NnError> {
        Self::fit_observed(inputs, in_dim, targets, cfg, init, None, rng, &mut |_| {})
    }

    /// [`Net::fit`], with a consistency loss on unlabeled inputs where `consistency` is given
    /// ([`crate::consistency`]; `rng` draws what it draws without it, the unlabeled rows and
    /// their perturbations come from the generator of its `seed`), telling `on_epoch` about
    /// each finished epoch (for progress bars).
    #[allow(clippy::too_many_arguments)]
    pub fn fit_observed(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        consistency: Option<&Consistency>,
        rng: &mut EnvRng,
        on_epoch: &mut dyn FnMut(&EpochProgress),
    ) -> Result<(Net, FitReport), NnError> {
        Self::fit_with(
            inputs,
            in_dim,
            targets,
            cfg,
            init,
            consistency,
            rng,
            on_epoch,
            false,
        )
    }

    /// [`Net::fit_observed`]; `burn_on_cpu` trains on the CPU through burn's autodiff instead
    /// of [`crate::cpu_fit`] (the tests compare the two).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn fit_with(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        consistency: Option<&Consistency>,
        rng: &mut EnvRng,
        on_epoch: &mut dyn FnMut(&EpochProgress),
        burn_on_cpu: bool,
    ) -> Result<(Net, FitReport), NnError> {
        let _flush = crate::FlushSubnormals::new();
        cfg.check().map_err(NnError::BadConfig)?;
        let head = targets.head()?;
        let n = check_data(inputs, in_dim, targets)?;
        if let Some(c) = consistency {
            c.check(in_dim)?;
        }
        let out_dim = head.out_dim();
        if let Some(prev) = init {
            check_init(prev, in_dim, &cfg.hidden, &head)?;
        }
        let device = select_device(&cfg.device)?;
        let discrete = matches!(head, Head::Discrete { .. });

        // The split.
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(rng);
        let n_val = if n < MIN_SAMPLES_FOR_VALIDATION {
            0
        } else {
            ((n as f64 * cfg.validation_fraction).round() as usize).min(n - 1)
        };
        let (val_idx, train_idx) = order.split_at(n_val);
        let mut train_idx = train_idx.to_vec();

        let standardizer = match init {
            Some(prev) => prev.standardizer.clone(),
            None => Standardizer::fit(inputs, in_dim, train_idx.iter().copied()),
        };
        let x = standardizer.apply_rows(inputs, in_dim);
        let y = targets.rows();
        let unlabeled = consistency.map(|c| Unlabeled {
            x: standardizer.apply_rows(c.inputs, in_dim),
            in_dim,
            weight: c.weight as f32,
            noise: c.noise as f32,
            perturbed: c.perturbed.clone(),
        });
        let mut unlabeled_rng = EnvRng::seed_from_u64(consistency.map_or(0, |c| c.seed));
        // Each minibatch is joined by as many unlabeled rows.
        let step_rows = cfg.batch_size * if unlabeled.is_some() { 2 } else { 1 };

        let layers = match init {
            Some(prev) => prev.layers.clone(),
            None => init_layers(&layer_dims(in_dim, &cfg.hidden, out_dim), rng),
        };

        let mut trainer = if device == Device::flex() && !burn_on_cpu {
            // The plain-Rust step (crate::cpu_fit): labels go in as one float per sample.
            let (loss, y) = match targets {
                Targets::Discrete { labels, .. } => (
                    Loss::CrossEntropy,
                    labels.iter().map(|&l| l as f32).collect(),
                ),
                Targets::Continuous { .. } => (Loss::Mse, y),
            };
            let rows = step_rows.max(n_val.min(VAL_CHUNK));
            let pool = FitPool::current();
            let par = pool.parallelism();
            // A second net for validating one epoch's weights while the next epoch trains,
            // where there is a second thread to do it on.
            let validator = (n_val > 0 && !matches!(pool, FitPool::Calling))
                .then(|| Box::new(CpuMlp::new(&layers, loss, n_val.min(VAL_CHUNK), 1e-8, par)));
            Trainer::Cpu {
                mlp: Box::new(CpuMlp::new(&layers, loss, rows, 1e-8, par)),
                y,
                pool,
                validator,
            }
        } else {
            let ad = device.clone().autodiff();
            // The validation set, uploaded once to the plain (no-autodiff) device.
            let val_chunks: Vec<(Tensor<2>, Tensor<2>)> = val_idx
                .chunks(VAL_CHUNK)
                .map(|c| {
                    (
                        gather(&x, in_dim, c, &device),
                        gather(&y, out_dim, c, &device),
                    )
                })
                .collect();
            Trainer::Burn {
                model: BurnMlp::from_dense(&layers, &ad),
                optim: burn::optim::AdamConfig::new().with_epsilon(1e-8).init(),
                ad,
                val_chunks,
                y,
            }
        };
        let val_loss = |trainer: &mut Trainer| -> Result<f64, NnError> {
            Ok(trainer.val_loss_sum(&x, val_idx, discrete)? / n_val as f64)
        };

        let validating = n_val > 0;
        let mut report = FitReport {
            train_samples: train_idx.len(),
            val_samples: n_val,
            ..FitReport::default()
        };
        let mut best_layers = layers;
        if validating {
            let v = val_loss(&mut trainer)?;
            report.val_losses.push(v);
            report.best_val_loss = Some(v);
        }
        let patience = cfg.patience.max(1);
        let mut since_best = 0;
        // The loss of the last improvement by more than `min_delta`.
        let mut anchor = report.best_val_loss.unwrap_or(f64::INFINITY);
        // The next epoch's summed training and consistency losses when it was trained while
        // this one's weights were validated (`Trainer::validate_while_training`).
        let mut trained_ahead: Option<(f64, f64)> = None;
        // An epoch's draws: its shuffle, then (with a consistency loss) its unlabeled rows'.
        let draw = |train_idx: &mut Vec<usize>, rng: &mut EnvRng, unlabeled_rng: &mut EnvRng| {
            train_idx.shuffle(rng);
            unlabeled
                .as_ref()
                .map(|u| (u, Unlabeled::epoch_rng(unlabeled_rng)))
        };
        for epoch in 1..=cfg.max_epochs {
            let (train_sum, consistency_sum) = match trained_ahead.take() {
                Some(sums) => sums,
                None => {
                    let u = draw(&mut train_idx, rng, &mut unlabeled_rng);
                    trainer.epoch(
                        &x,
                        in_dim,
                        out_dim,
                        &train_idx,
                        u,
                        cfg.batch_size,
                        cfg.learning_rate,
                        discrete,
                    )?
                }
            };
            let train_loss = train_sum / train_idx.len() as f64;
            report.train_losses.push(train_loss);
            if unlabeled.is_some() {
                // Per unlabeled row: one minibatch of them per labeled one.
                let steps = train_idx.len().div_ceil(cfg.batch_size);
                let rows = (steps * cfg.batch_size) as f64;
                report.consistency_losses.push(consistency_sum / rows);
            }
            report.final_train_loss = Some(train_loss);
            report.epochs = epoch;
            tracing::trace!(epoch, train_loss, "nn epoch");
            let progress = |val_loss| EpochProgress {
                epoch,
                max_epochs: cfg.max_epochs,
                train_loss,
                val_loss,
            };
            if !validating {
                on_epoch(&progress(None));
                continue;
            }
            // With a second thread, this epoch's weights are validated while the next epoch
            // trains: its shuffle is drawn first, as the sequential loop would draw it next,
            // and undone below if this epoch ends the fit. The numbers are those of validating
            // and then training.
            let rng_before_next =
                (epoch < cfg.max_epochs && trainer.can_train_ahead()).then(|| {
                    let before = rng.clone();
                    let u = draw(&mut train_idx, rng, &mut unlabeled_rng);
                    (before, u)
                });
            let v = if let Some((_, u)) = &rng_before_next {
                let (v, next) = trainer.validate_while_training(
                    &x,
                    val_idx,
                    &train_idx,
                    u.as_ref().map(|(u, r)| (*u, r.clone())),
                    cfg.batch_size,
                    cfg.learning_rate,
                );
                trained_ahead = Some(next);
                v / n_val as f64
            } else {
                val_loss(&mut trainer)?
            };
            on_epoch(&progress(Some(v)));
            report.val_losses.push(v);
            if report.best_val_loss.is_none_or(|b| v < b) {
                report.best_val_loss = Some(v);
                report.best_epoch = epoch;
                best_layers = trainer.to_dense(rng_before_next.is_some())?;
            }
            if v < anchor - cfg.min_delta {
                anchor = v;
                since_best = 0;
            } else {
                since_best += 1;
                if since_best >= patience {
                    report.stopped_early = epoch < cfg.max_epochs;
                    // The epoch trained ahead is dropped, its shuffle with it.
                    if let Some((before, _)) = rng_before_next {
                        *rng = before;
                    }
                    break;
                }
            }
        }
        if !validating {
            report.best_epoch = report.epochs;
            if report.epochs > 0 {
                best_layers = trainer.to_dense(false)?;
            }
        }
        tracing::debug!(
            epochs = report.epochs,
            best_epoch = report.best_epoch,
            best_val_loss = report.best_val_loss,
            "nn fit done"
        );
        let net = Net {
            layers: best_layers,
            standardizer,
            head,
            activation: Activation::Relu,
        };
        Ok((net, report))
    }
}

/// The training step of [`Net::fit`]: plain Rust on the CPU ([`crate::cpu_fit`]), burn's
/// autodiff on other devices.
enum Trainer {
    Cpu {
        mlp: Box<CpuMlp>,
        /// Class labels as floats, or the regression targets' rows.
        y: Vec<f32>,
        pool: FitPool,
        /// With more than one thread: the net that validates a copy of `mlp`'s weights while
        /// `mlp` trains on.
        validator: Option<Box<CpuMlp>>,
    },
    Burn {
        model: BurnMlp,
        optim: burn::optim::ModuleOptimizer,
        ad: Device,
        val_chunks: Vec<(Tensor<2>, Tensor<2>)>,
        /// The targets as float rows (one-hot for labels).
        y: Vec<f32>,
    },
}

impl Trainer {
    /// One epoch of Adam over the minibatches of `train_idx` (in that order), each joined by
    /// as many of `unlabeled`'s rows where given (drawn from its generator); the summed
    /// supervised and consistency losses.
    #[allow(clippy::too_many_arguments)]
    fn epoch(
        &mut self,
        x: &[f32],
        in_dim: usize,
        out_dim: usize,
        train_idx: &[usize],
        unlabeled: Option<(&Unlabeled, EnvRng)>,
        batch_size: usize,
        lr: f64,
        discrete: bool,
    ) -> Result<(f64, f64), NnError> {
        match self {
            Trainer::Cpu { mlp, y, pool, .. } => {
                Ok(pool.run(|| cpu_epoch(mlp, x, y, train_idx, unlabeled, batch_size, lr)))
            }
            Trainer::Burn {
                model,
                optim,
                ad,
                y,
                ..
            } => {
                let mut acc: Option<Tensor<1>> = None;
                let mut unlabeled = unlabeled;
                let mut consistency_sum = 0f64;
                for batch in train_idx.chunks(batch_size) {
                    let xb = gather(x, in_dim, batch, ad);
                    let yb = gather(y, out_dim, batch, ad);
                    let sum = loss_sum(model.forward(xb), yb, discrete);
                    let mut loss = sum.clone().div_scalar(batch.len() as f32);
                    if let Some((u, rng)) = &mut unlabeled {
                        let b = u.batch(batch_size, rng);
                        let rows = |v: Vec<f32>| tensor2(v, b.rows, in_dim, &*ad);
                        let target = model.forward(rows(b.clean.clone())).detach();
                        let c = consistency_sum_burn(
                            model.forward(rows(b.perturbed)),
                            target,
                            discrete,
                        );
                        consistency_sum += scalar(c.clone().detach())?;
                        loss = loss + c.mul_scalar(u.weight / b.rows as f32);
                    }
                    let grads = GradientsParams::from_grads(loss.backward(), &*model);
                    let taken = std::mem::replace(model, BurnMlp::empty());
                    *model = optim.step(lr, taken, grads);
                    let sum = sum.detach();
                    acc = Some(match acc {
                        Some(a) => a + sum,
                        None => sum,
                    });
                }
                Ok((acc.map_or(Ok(f64::NAN), scalar)?, consistency_sum))
            }
        }
    }

    /// The summed loss over the validation rows `val_idx`.
    fn val_loss_sum(
        &mut self,
        x: &[f32],
        val_idx: &[usize],
        discrete: bool,
    ) -> Result<f64, NnError> {
        match self {
            Trainer::Cpu { mlp, y, pool, .. } => Ok(pool.run(|| mlp.loss_sum(x, y, val_idx))),
            Trainer::Burn {
                model, val_chunks, ..
            } => {
                let model = model.valid();
                let mut total = 0f64;
                for (vx, vy) in val_chunks.iter() {
                    total += scalar(loss_sum(model.forward(vx.clone()), vy.clone(), discrete))?;
                }
                Ok(total)
            }
        }
    }

    /// Whether [`Trainer::validate_while_training`] can run (the CPU trainer on more than one
    /// thread).
    fn can_train_ahead(&self) -> bool {
        matches!(
            self,
            Trainer::Cpu {
                validator: Some(_),
                ..
            }
        )
    }

    /// The summed loss over `val_idx` of the current weights, and the summed training loss of
    /// one epoch over `train_idx` trained from them, side by side: the validation on a copy of
    /// the weights (`Trainer::to_dense(true)` afterwards), on the pool's other thread.
    /// Only where [`Trainer::can_train_ahead`]; otherwise NaNs.
    fn validate_while_training(
        &mut self,
        x: &[f32],
        val_idx: &[usize],
        train_idx: &[usize],
        unlabeled: Option<(&Unlabeled, EnvRng)>,
        batch_size: usize,
        lr: f64,
    ) -> (f64, (f64, f64)) {
        let Trainer::Cpu {
            mlp,
            y,
            pool,
            validator: Some(validator),
        } = self
        else {
            return (f64::NAN, (f64::NAN, f64::NAN));
        };
        validator.copy_weights_from(mlp);
        let y = &*y;
        let (train, val) = pool.run(|| {
            crate::FlushSubnormals::join(
                || cpu_epoch(mlp, x, y, train_idx, unlabeled, batch_size, lr),
                || validator.loss_sum(x, y, val_idx),
            )
        });
        (val, train)
    }

    /// The weights trained so far, or with `validated` those the last
    /// [`Trainer::validate_while_training`] validated.
    fn to_dense(&self, validated: bool) -> Result<Vec<Dense>, NnError> {
        match self {
            Trainer::Cpu {
                validator: Some(v), ..
            } if validated => Ok(v.to_dense()),
            Trainer::Cpu { mlp, .. } => Ok(mlp.to_dense()),
            Trainer::Burn { model, .. } => model.to_dense(),
        }
    }
}

/// One epoch of the CPU trainer: Adam on `train_idx`'s minibatches in order, each joined by as
/// many of `unlabeled`'s rows where given; the summed supervised and consistency losses.
fn cpu_epoch(
    mlp: &mut CpuMlp,
    x: &[f32],
    y: &[f32],
    train_idx: &[usize],
    unlabeled: Option<(&Unlabeled, EnvRng)>,
    batch_size: usize,
    lr: f64,
) -> (f64, f64) {
    let lr = lr as f32;
    let batches = train_idx.chunks(batch_size);
    match unlabeled {
        None => (batches.map(|b| mlp.step(x, y, b, lr)).sum(), 0.0),
        Some((u, mut rng)) => batches.fold((0.0, 0.0), |(s, c), b| {
            let ub = u.batch(batch_size, &mut rng);
            let (ds, dc) = mlp.step_consistent(x, y, b, &ub, u.weight, lr);
            (s + ds, c + dc)
        }),
    }
}

/// The consistency loss of burn's path ([`crate::consistency`]), summed over the rows: the KL
/// divergence of `out`'s softmax from `target`'s (logits, held constant), or the mean over the
/// outputs of the squared difference.
fn consistency_sum_burn(out: Tensor<2>, target: Tensor<2>, discrete: bool) -> Tensor<1> {
    if discrete {
        let log_p = activation::log_softmax(target, 1);
        let p = log_p.clone().exp();
        (p * (log_p - activation::log_softmax(out, 1))).sum()
    } else {
        mse_sum(out, target)
    }
}

fn check_init(prev: &Net, in_dim: usize, hidden: &[usize], head: &Head) -> Result<(), NnError> {
    let mismatch = |s: String| Err(NnError::InitMismatch(s));
    if prev.in_dim() != in_dim {
        return mismatch(format!(
            "it takes {} inputs, the data has {in_dim}",
            prev.in_dim()
        ));
    }
    if prev.hidden() != hidden {
        return mismatch(format!(
            "its hidden layers are {:?}, the config asks for {hidden:?}",
            prev.hidden()
        ));
    }
    match (&prev.head, head) {
        (Head::Discrete { n: a }, Head::Discrete { n: b }) if a == b => Ok(()),
        (Head::Continuous { dim: a, .. }, Head::Continuous { dim: b, .. }) if a == b => Ok(()),
        (a, b) => mismatch(format!("its head is {a:?}, the targets need {b:?}")),
    }
}
