"""Training a trajectory CVAE (beta-AgentFormer or the MLP reference) with the PrefCVAE loss.

Loss per step (AgentFormer's nuScenes recipe without DLow, plus the paper's preference term),
in :mod:`predictor.training.loss`:

* ``recon``   — squared error of the decode of one posterior sample, summed over the observed
  future frames (``fut_mask``) and x/y, averaged over agents;
* ``kl``      — KL(q(z|x,y) || p(z|x)) summed over latent dims, floored at ``kl_min_clip``;
* ``variety`` — best-of-K squared error of K prior samples (K = ``train.sample_k``);
* ``pref``    — ``predictor.prefcvae`` term, lambda * mean(b * L_pref), b ~ Bernoulli(nu).

All decodes of a step share one ``model.decode`` call (S = 1 + K + 2P samples).

Run folder ``out``: ``config.yaml`` (resolved), ``log.csv`` (every loss term, train and val
rows), ``tb/`` (TensorBoard), ``ckpt/epoch_NNN.pt`` (last ``keep_last`` kept, with
optimizer/scheduler/RNG state), ``best.pt`` (by val minADE_5, weights only). A resumed run
continues from the newest intact epoch checkpoint (a killed run loses at most its partial
epoch) and gives the same weights as an uninterrupted run: the shuffle order and the global
RNG are re-seeded from (seed, epoch, rank) at every epoch start. The data, the config and an
``init`` checkpoint are read before the folder is made; a run that fails before its first
epoch checkpoint removes the folders it created (never a folder that was there before).

Validation (every ``train.val_every`` epochs and after the last) is
:func:`predictor.training.validation.validate`: minADE_5 / minFDE_5 of 5 prior samples and a
9-level traversal of the first semantic dim (``vel_min``, ``vel_max``, ``monotonic``,
``vr_agent``), scored by ``predictor.scoring`` as the evaluation is.

Distributed: ``torchrun --nproc_per_node 2 -m predictor.cli.train --data D --out R ...`` (gloo
on CPU, nccl on CUDA; each rank takes an equal share of the shuffled windows, batched by similar
agent counts); rank 0 logs, validates and writes checkpoints. CUDA steps run under autocast
(bfloat16) when ``train.amp``.

Modules: ``loop`` (:func:`train`, the sequence of steps), ``loss``, ``batches`` (datasets,
the bucketed sampler, loaders), ``validation``, ``run_folder`` (log, checkpoints, RNG).
Imported by ``predictor.cli.train`` and by users' Python code; nothing else in ``predictor``
imports it.
"""

from predictor.training.batches import BucketBatchSampler, make_loader, open_dataset, window_sizes
from predictor.training.loop import train
from predictor.training.loss import LossModule
from predictor.training.validation import validate

__all__ = ["BucketBatchSampler", "LossModule", "make_loader", "open_dataset", "train", "validate", "window_sizes"]
