# Named configurations. Every entry cites the paper table and row it reproduces.
# Resolution: base -> override -> ablate -> preset -> --set -> validate, in one function
# (src/spatialactor_core/resolve.py; the schema of this file: config/registry_specs.py).
# `spatialactor registry show NAME` prints the result.
schema: 1

presets:
  # `paper` is the entries as written (the reference sizes). `tiny` keeps every kind and shrinks it
  # to what trains on 2 CPU cores: 4 views of 128x128, a few million trainable parameters. A kind
  # `kinds:` does not list (a plugin's) takes the settings its own tiny() sets (`unlisted_kinds`).
  tiny:
    # text_condition add: the instruction's mean token is also added to every visual token. The
    # paper's towers arrive pre-trained and aligned (CLIP); trained from scratch here, the cpu-scale
    # models that met the instruction only in the scene-level attention ignored it (another colour
    # word moved their point by 0.0 cm, benchmarks/results/language_probe.md) and failed on the
    # wrong object; with it the same run scored 56.7 % instead of 40 %.
    model: {width: 96, heads: 4, view_layers: 2, scene_layers: 2, ffn_mult: 2, neck_width: 48, dropout: 0.0,
            text_condition: add}
    unlisted_kinds: tiny
    kinds:
      # The text towers are trained here, not frozen as in RVT-2: RVT-2 freezes CLIP's pre-trained
      # tower, a frozen randomly initialised one only scrambles the instruction. On the quickstart's
      # data (600 steps) training it took held-out error from 4.6 to 3.5 cm and success from 5 / 10
      # to 9 / 10 (benchmarks/results/text_tower.md).
      clip: {arch: tiny, freeze_text: false}
      dino: {variant: tiny, freeze_text: false}
      depth_resnet: {variant: tiny}
      entangled: {variant: tiny}
      depth_anything_v2: {variant: tiny}
      depth_anything_v1: {variant: tiny}
      zoedepth: {variant: tiny}
      sgm_gate: {mid_channels: 16}
      heatmap_se3: {grid_size: 24, mlp_hidden: 64}
    # lr 3e-3 and translation-only augmentation: benchmarks/results/learning.md. With real cameras a
    # world-frame yaw changes the rotation target but not the images (the paper's yaw suits
    # re-rendered virtual views).
    train: {batch_size: 8, lr_reference_batch: 8, lr: 3.0e-3, warmup_steps: 50, aug_yaw_deg: 0}
  # `tiny` with the frozen Depth-Anything-V2 expert pre-trained offline in simulation
  # (`spatialactor pretrain-expert --suite core --variant tiny --out DIR/spatialactor-expert-tiny`,
  # found through $SPATIALACTOR_WEIGHTS=DIR): a randomly initialised frozen expert gives SGM nothing.
  tiny-sim-expert:
    base: tiny
    kinds:
      depth_anything_v2: {variant: tiny, weights: {name: spatialactor-expert-tiny}}
      # the sgm_expert table's other expert, pre-trained the same way
      # (`spatialactor pretrain-expert --kind zoedepth ... --out DIR/spatialactor-zoedepth-tiny`)
      zoedepth: {variant: tiny, weights: {name: spatialactor-zoedepth-tiny}}

# Paper tables that `spatialactor reproduce TABLE --scale S` runs: every row is an entry above or
# below, trained with the same data, steps and seeds (the scale's settings apply to every row).
tables:
  ablation:
    paper: tab:ablation
    rows: [rvt2-baseline, spatialactor-decouple-only, spatialactor-no-spt, spatialactor]
    eval_noise: [none, heavy]
    # as the reference code runs it: the heavy column from runs trained under heavy noise
    train_noise: matched
    paper_numbers:
      rvt2-baseline: [81.4, 57.0]
      spatialactor-decouple-only: [85.1, 68.7]
      spatialactor-no-spt: [86.4, 73.9]
      spatialactor: [87.4, 76.4]
    claims:
      - {text: "Decoupling beats the entangled baseline (81.4 -> 85.1)", better: spatialactor-decouple-only, than: rvt2-baseline, noise: none}
      - {text: "Decoupling beats the entangled baseline (57.0 -> 68.7)", better: spatialactor-decouple-only, than: rvt2-baseline, noise: heavy}
      - {text: "SGM helps, most under heavy noise (68.7 -> 73.9)", better: spatialactor-no-spt, than: spatialactor-decouple-only, noise: heavy}
      - {text: "SGM helps without noise (85.1 -> 86.4)", better: spatialactor-no-spt, than: spatialactor-decouple-only, noise: none}
      - {text: "SPT helps (86.4 -> 87.4)", better: spatialactor, than: spatialactor-no-spt, noise: none}
      - {text: "SPT helps under heavy noise (73.9 -> 76.4)", better: spatialactor, than: spatialactor-no-spt, noise: heavy}
      - {text: "SpatialActor beats RVT-2 (81.4 -> 87.4)", better: spatialactor, than: rvt2-baseline, noise: none}
  noise:
    # The reference code adds the configured noise in its training update and in its evaluation
    # step, reading it back from the checkpoint: one run per method and level, trained under it.
    paper: tab:noise_results
    rows: [rvt2-baseline, spatialactor]
    eval_noise: [light, middle, heavy]
    train_noise: matched
    paper_numbers:
      rvt2-baseline: [72.5, 68.4, 57.0]
      spatialactor: [86.4, 85.3, 76.4]
    claims:
      - {text: "SpatialActor beats RVT-2 under light noise (+13.9)", better: spatialactor, than: rvt2-baseline, noise: light}
      - {text: "SpatialActor beats RVT-2 under middle noise (+16.9)", better: spatialactor, than: rvt2-baseline, noise: middle}
      - {text: "SpatialActor beats RVT-2 under heavy noise (+19.4)", better: spatialactor, than: rvt2-baseline, noise: heavy}
  noise_clean_trained:
    # The project's extra table: the clean-trained runs evaluated at every noise level (robustness
    # to noise never seen in training); not what the paper's numbers measure.
    paper: "none (project variant of tab:noise_results: trained clean, evaluated under noise)"
    rows: [rvt2-baseline, spatialactor]
    eval_noise: [light, middle, heavy]
  backbone:
    paper: tab:backbone
    rows: [spatialactor-dino, spatialactor]
    paper_numbers: {spatialactor-dino: [86.5], spatialactor: [87.4]}
  view:
    # Both rows on RVT-2's virtual views with the zoomed second stage, the paper's setting: the head
    # triangulates the views' heatmaps, so one real camera cannot place a point along its ray (it is
    # refused), while one camera's point cloud renders into the three virtual views as four do.
    paper: tab:view
    rows: [spatialactor-single-view, spatialactor-virtual-2stage]
    paper_numbers: {spatialactor-single-view: [80.0], spatialactor-virtual-2stage: [87.4]}
  data_scaling:
    paper: tab:data_scaling
    rows: [spatialactor-demos-25, spatialactor-demos-50, spatialactor, spatialactor-demos-200, spatialactor-demos-500]
    # The paper's 25 to 500 demos per task are 1/4 to 5 times its 100; a scale that sets its own
    # data.demos_per_task would give every row that one, so each such scale says the rows' here.
    scale_sets:
      cpu:  # 64 per task: 16 to 320 (the 320-per-task set links the 64 of the scale's own set and plans the rest)
        spatialactor-demos-25: [data.demos_per_task=16]
        spatialactor-demos-50: [data.demos_per_task=32]
        spatialactor-demos-200: [data.demos_per_task=128]
        spatialactor-demos-500: [data.demos_per_task=320]
    paper_numbers:
      spatialactor-demos-25: [69.3]
      spatialactor-demos-50: [73.0]
      spatialactor: [75.4]
      spatialactor-demos-200: [80.0]
      spatialactor-demos-500: [81.3]
  fewshot:
    # Pre-train on six core tasks (the rows' `entry:` init runs, at the scale's data budget), then
    # fine-tune on the two novel tasks with 10 demos each and evaluate on those.
    paper: tab:few_shot_results
    rows: [rvt2-baseline-fewshot, spatialactor-fewshot]
    set: [data.suite=core]  # the rows and their pre-training runs
    row_set: [data.demos_per_task=10, eval.suite=fewshot_novel]  # the fine-tuning runs only
    paper_numbers: {rvt2-baseline-fewshot: [46.9], spatialactor-fewshot: [79.2]}
  # The SGM's frozen expert: named sgm_expert, since benchmarks/results/depth_expert.md is the
  # experts' offline benchmark (benchmarks/depth_expert.py)
  sgm_expert:
    # The expert is there for noisy depth (SGM): both levels, each trained under its noise as the
    # ablation table's runs (which this table's spatialactor rows are).
    paper: "none (project ablation: Depth-Anything-V2 vs ZoeDepth)"
    rows: [spatialactor, spatialactor-zoedepth]
    eval_noise: [none, heavy]
    train_noise: matched
  views:
    # What the networks look at: the four cameras, RVT-2's orthographic virtual views of their
    # point cloud, and the virtual views with the zoomed second stage. The paper follows RVT-2
    # (virtual views, two stages); RVT's appendix reports 27.2 % for input cameras. Heavy noise is
    # defined on the cloud, so only the virtual rows see it as the paper does.
    paper: "none (RVT-2's renderer and stages, which the paper builds on)"
    rows: [spatialactor, spatialactor-virtual, spatialactor-virtual-2stage, rvt2-baseline, rvt2-baseline-virtual,
           rvt2-baseline-virtual-2stage]
    eval_noise: [none, heavy]
    train_noise: matched
    # the reading the table is for: whether the paper's setting (virtual views, two stages) beats the
    # cameras at this scale, for SpatialActor and for the baseline, clean and under Heavy noise
    claims:
      - {text: "Virtual views with the zoomed stage beat the cameras (RVT: 27.2 % on input cameras)", better: spatialactor-virtual-2stage, than: spatialactor, noise: none}
      - {text: "Virtual views with the zoomed stage beat the cameras under heavy noise", better: spatialactor-virtual-2stage, than: spatialactor, noise: heavy}
      - {text: "The same for the entangled baseline", better: rvt2-baseline-virtual-2stage, than: rvt2-baseline, noise: none}
      - {text: "The same for the entangled baseline under heavy noise", better: rvt2-baseline-virtual-2stage, than: rvt2-baseline, noise: heavy}

# Budgets: `set` is applied to every row after the preset (same data, steps and seeds for all).
scales:
  smoke:
    preset: tiny
    demos_per_variation: 1
    set: [data.suite=smoke, data.demos_per_task=2, train.steps=10, train.warmup_steps=2, train.checkpoint_every=5,
          eval.suite=smoke, eval.episodes=2, "eval.seeds=[0]"]
  # cpu: the ablation, noise and views tables on 2 CPU cores (split over two single-threaded
  # processes by benchmarks/cpu_tables.sh). Trained under each evaluation noise (train_noise:
  # matched), the ablation table is 4 rows x 2 levels and the noise table 2 rows x 3 levels (its
  # heavy runs are the ablation table's): 12 runs per training seed; the views table adds 8. Every
  # row trains on the tasks it is evaluated on (those whose keyframes the oracle replays), with the
  # same demos, steps and seeds. Budget from probes of the full model (benchmarks/results/cpu_probe.md):
  # with 4 demos per variation the model memorised its keyframes (0.3 cm) and reached 40-47 % at
  # 1000-3000 steps, held-out 2.8-4.3 cm, and LiftPegUpright, the one task with a single variation,
  # had 4 demos where the others had 32 (0 / 5 episodes, from a held-out error of 0.6 cm: its
  # closed loop left the 4 demonstrated states). Now 8 per variation and at least 64 per task: 50 / 43 %
  # at 1000 / 2000 steps, 2.7 / 2.8 cm held out (one seed, 30 episodes): the second 1000 steps bought
  # nothing, so the scale trains 1000 (a run is ~25 min at 1.3 s per step, one thread).
  cpu:
    preset: tiny-sim-expert
    demos_per_variation: 8
    min_demos_per_task: 64  # a one-variation task gets 64 demos, not 8
    seeds: [0, 1, 2]
    heldout_per_variation: 1  # held-out demos of the eval suite for the keyframe errors
    script: benchmarks/cpu_tables.sh  # runs this scale's tables on 2 cores
    set: [data.suite=replayable, data.demos_per_task=64, train.steps=1000, train.checkpoint_every=250,
          eval.suite=replayable, eval.episodes=5, eval.max_keyframes=10]
  paper:
    preset: paper
    demos_per_variation: 25
    min_demos_per_task: 100  # the paper's 100 per task, also for a task with fewer than 4 variations
    set: [data.suite=core]

configs:
  spatialactor:
    description: SpatialActor with every contribution (decoupled encoders, SGM, SPT).
    paper: {table: tab:ablation, row: "Decouple + SGM + SPT (87.4 / 76.4)"}
    pipeline:
      semantic: {kind: clip, arch: RN101}
      geometry: {kind: depth_resnet, depth: 50}
      depth_expert: {kind: depth_anything_v2, variant: vitb}
      fusion: {kind: sgm_gate}
      posenc: {kind: rotary3d}
      head: {kind: heatmap_se3}

  spatialactor-no-spt:
    paper: {table: tab:ablation, row: "Decouple + SGM (86.4 / 73.9)"}
    base: spatialactor
    ablate: [spt]

  spatialactor-decouple-only:
    paper: {table: tab:ablation, row: "Decouple (85.1 / 68.7)"}
    base: spatialactor-no-spt
    ablate: [sgm]

  rvt2-baseline:
    description: The entangled RVT-2-style baseline (RGB, depth and xyz in one encoder).
    paper: {table: tab:ablation, row: "none (81.4 / 57.0)"}
    base: spatialactor-decouple-only
    ablate: [decouple]

  spatialactor-dino:
    paper: {table: tab:backbone, row: "DINO (86.5)"}
    base: spatialactor
    override:
      semantic: {kind: dino, variant: vitb14}

  spatialactor-clip-vit:
    paper: {table: tab:backbone, row: "CLIP (87.4), ViT-B/16 vision tower instead of RN101"}
    base: spatialactor
    override:
      semantic: {kind: clip, arch: "ViT-B/16"}

  spatialactor-zoedepth:
    description: ZoeDepth instead of Depth-Anything-V2 as the frozen depth expert.
    paper: {table: "none (the paper cites ZoeDepth as an expert, Related Works)", row: "project ablation"}
    base: spatialactor
    override:
      depth_expert: {kind: zoedepth, variant: nk}

  spatialactor-sim-expert:
    description: >-
      SpatialActor whose frozen depth expert is the project's own Depth-Anything-V2 (tiny),
      pre-trained on simulated RGB-D by `spatialactor pretrain-expert --suite core --out DIR`;
      found as `spatialactor-expert-tiny` in a directory of $SPATIALACTOR_WEIGHTS.
    paper: {table: tab:ablation, row: "Decouple + SGM + SPT, expert pre-trained offline in simulation"}
    base: spatialactor
    override:
      depth_expert: {kind: depth_anything_v2, variant: tiny, weights: {name: spatialactor-expert-tiny}}

  spatialactor-single-view:
    description: The front camera alone, its point cloud rendered into the virtual views, two stages.
    paper: {table: tab:view, row: "single view, front (80.0)"}
    base: spatialactor-virtual-2stage
    override:
      model: {views: [front]}

  spatialactor-virtual:
    description: SpatialActor on three orthographic virtual views (top, front, side) of the cameras' point cloud.
    paper: {table: "views (RVT-2's renderer)", row: "virtual views, one stage"}
    base: spatialactor
    # The depth expert reads the camera RGB it was trained on, its features carried into the views:
    # its depth there is better than on the virtual RGB (0.38 against 0.62 abs-rel,
    # benchmarks/results/expert_views.md).
    override:
      model: {virtual_views: {stages: 1, expert_input: cameras}}
  spatialactor-virtual-2stage:
    description: SpatialActor on virtual views with RVT-2's second stage, zoomed x4 around the first stage's point.
    paper: {table: "views (RVT-2's renderer)", row: "virtual views, two stages (the paper's setting)"}
    base: spatialactor
    override:
      model: {virtual_views: {stages: 2, expert_input: cameras}}
  rvt2-baseline-virtual:
    paper: {table: "views (RVT-2's renderer)", row: "RVT-2 baseline, virtual views, one stage"}
    base: rvt2-baseline
    override:
      model: {virtual_views: {stages: 1}}
  rvt2-baseline-virtual-2stage:
    paper: {table: "views (RVT-2's renderer)", row: "RVT-2 baseline, virtual views, two stages (RVT-2 itself)"}
    base: rvt2-baseline
    override:
      model: {virtual_views: {stages: 2}}

  # Noise table: trained and evaluated under the same point-cloud noise level.
  rvt2-baseline-light:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "RVT-2, Light"}
    base: rvt2-baseline
    train: {noise: light}
    eval: {noise: light}
  rvt2-baseline-middle:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "RVT-2, Middle"}
    base: rvt2-baseline
    train: {noise: middle}
    eval: {noise: middle}
  rvt2-baseline-heavy:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "RVT-2, Heavy"}
    base: rvt2-baseline
    train: {noise: heavy}
    eval: {noise: heavy}
  spatialactor-light:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "SpatialActor, Light"}
    base: spatialactor
    train: {noise: light}
    eval: {noise: light}
  spatialactor-middle:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "SpatialActor, Middle"}
    base: spatialactor
    train: {noise: middle}
    eval: {noise: middle}
  spatialactor-heavy:
    paper: {table: "tab:noise_results (project variant, trained under the noise)", row: "SpatialActor, Heavy"}
    base: spatialactor
    train: {noise: heavy}
    eval: {noise: heavy}

  # Data scaling (appendix): demonstrations per task.
  spatialactor-demos-25:
    paper: {table: tab:data_scaling, row: "25 (69.3)"}
    base: spatialactor
    data: {demos_per_task: 25}
  spatialactor-demos-50:
    paper: {table: tab:data_scaling, row: "50 (73.0)"}
    base: spatialactor
    data: {demos_per_task: 50}
  spatialactor-demos-200:
    paper: {table: tab:data_scaling, row: "200 (80.0)"}
    base: spatialactor
    data: {demos_per_task: 200}
  spatialactor-demos-500:
    paper: {table: tab:data_scaling, row: "500 (81.3)"}
    base: spatialactor
    data: {demos_per_task: 500}

  # Few-shot (tab:few_shot_results): multi-task pre-training without the novel tasks, then
  # fine-tuning from those weights on the novel tasks (suite `fewshot_novel`) with 10 demos each.
  spatialactor-fewshot-pretrain:
    paper: {table: tab:few_shot_results, row: "SpatialActor, multi-task pre-training"}
    base: spatialactor
    data:
      tasks: [SA-PickColorCube-v1, SA-PushCubeToTarget-v1, SA-PullColorCube-v1, SA-LiftPegUpright-v1,
              SA-PegInsertionSide-v1, SA-PlugCharger-v1]
  rvt2-baseline-fewshot-pretrain:
    paper: {table: tab:few_shot_results, row: "RVT-2, multi-task pre-training"}
    base: rvt2-baseline
    data:
      tasks: [SA-PickColorCube-v1, SA-PushCubeToTarget-v1, SA-PullColorCube-v1, SA-LiftPegUpright-v1,
              SA-PegInsertionSide-v1, SA-PlugCharger-v1]
  spatialactor-fewshot:
    paper: {table: tab:few_shot_results, row: "SpatialActor (79.2)"}
    base: spatialactor
    data: {tasks: [SA-StackColorCube-v1, SA-PlaceColorSphere-v1], demos_per_task: 10}
    train: {init_from: "entry:spatialactor-fewshot-pretrain"}
    eval: {suite: fewshot_novel}
  rvt2-baseline-fewshot:
    paper: {table: tab:few_shot_results, row: "RVT-2 (46.9)"}
    base: rvt2-baseline
    data: {tasks: [SA-StackColorCube-v1, SA-PlaceColorSphere-v1], demos_per_task: 10}
    train: {init_from: "entry:rvt2-baseline-fewshot-pretrain"}
    eval: {suite: fewshot_novel}
