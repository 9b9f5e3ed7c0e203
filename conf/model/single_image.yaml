# Single-image classifier (Supplementary "Baseline models", V1/V3).
kind: single_image
pretrained: false
weights_path: null
mlp_dropout: 0.1
frames_mode: final         # final: the final image of each sequence (paper) | all_padded: every padded frame (official)
