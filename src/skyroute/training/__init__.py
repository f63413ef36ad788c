"""skyroute.training: one training loop with hooks, the trainers it drives, calibration and
out-of-domain fitting (`skyroute train ...`; needs torch, the `train` extra).

`loop.fit(hooks, ...)` owns epochs, steps, the progress bar, validation cadence, the best
state and the time limit; each trainer supplies its batches, loss and validation as
`loop.Hooks`: `segmenter.train_segmenter` (the segmenter and the amodal network),
`visible_head.train_visible_head` and `inpainter.train`. Beside them: `calibrate` (the two
temperatures of a trained network) and `ood` (the out-of-domain statistics). Nothing on
the `plan` or `view` path imports this package.
"""
