"""The notebooks' figures and the caption under each, drawn from what the runs wrote (Matplotlib only).

:mod:`.viz`             scenes with their boxes, crops, heatmaps, training curves, saving at a readable size
:mod:`.figures`         encoder attention on the scene, ablation curves, the augmentation study's intervals
:mod:`.attention_viz`   the paper's Fig. 5 (qualitative examples) and per-token cross-attention
:mod:`.pick_rule`       which test samples the qualitative figure shows, by a stated rule
:mod:`.lookalike_panel` which look-alike test target the qualitative figure shows with two runs' sentences
:mod:`.encoder_viz`     the encoder's ω_G and ω per layer as region × region heatmaps
:mod:`.explorer`        one query decoded and drawn, and notebook 05's interactive explorer
:mod:`.figure_captions` what to see in each figure, its caption generated from the figure's own data
"""
