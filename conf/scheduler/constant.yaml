# A constant learning rate: the optimiser's `lr` at every epoch (a factor of 1 from the first epoch on).
_target_: torch.optim.lr_scheduler.ConstantLR
factor: 1.0
total_iters: 0
