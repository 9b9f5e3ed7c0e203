# Cosine annealing of the learning rate over all epochs, stepped once per epoch (Methods "Training"; the official
# trainer). Instantiated with the optimiser by `repro.training.modules.CountingModule.configure_optimizers`.
_target_: torch.optim.lr_scheduler.CosineAnnealingLR
T_max: ${trainer.max_epochs}
