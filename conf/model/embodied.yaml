# The embodied model (Methods "Model architecture"); docs/models.md lists paper vs official defaults.
kind: embodied
_target_: repro.models.EmbodiedCountingModel   # the network; the keys below that it takes are its hyperparameters
pretrained: false          # ImageNet AlexNet weights (E7-E12); read offline from the torch hub cache
weights_path: null         # or an explicit alexnet-owt-7be5be79.pth
joint_loss_weight: 0.3     # lambda (official 0.3; the Methods mention 0 and 1)
count_loss_steps: all      # all: CE at every padded step (official) | final: the final step only (paper's equation)
lstm_dropout: 0.3          # paper 0.3; official code 0.1
mlp_dropout: 0.1
modality_gate: false       # the official code's softmax gate (on in half of its grid)
motor_input: raw           # raw: joint angles (official) | zscore: train-split z-scores (earlier pipeline) | change: step differences / their train std
zero_inputs: none          # none | joints: zeros for the joints (frames only) | all: zeros for joints and frames (clock only)
visual_stream: true        # false: joints only, no visual encoder, frames never encoded (beyond the paper; docs/models.md)
hidden_size: 512
num_layers: 2
