# The documentation site: `mkdocs build --strict` (the test suite builds it: tests/test_docs.py).
site_name: mtrmap
site_description: Multi-directional traversability maps for ground robots, learned from physics simulation
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - docs/hooks.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide:
      - Start here: guide/index.md
      - Conventions and formats: guide/conventions.md
      - Terrain: guide/terrain.md
      - Simulation and labels: guide/simulation.md
      - Training and the pipeline: guide/training.md
      - Maps as robots see them: guide/sensor_maps.md
      - On the robot: guide/robot.md
      - Your own robot: guide/robots.md
      - Planning and driving: guide/planning.md
      - Closed-loop navigation: guide/navigation.md
      - On a ROS 2 graph: guide/ros2.md
      - Evaluating on your data: guide/evaluating.md
      - When things go wrong: guide/troubleshooting.md
  - Model card: model_card.md
  - Experiments:
      - experiments/index.md
      - v0.3: experiments/v03.md
      - v0.4: experiments/v04.md
      - Simulation timestep: experiments/sim_fidelity.md
      - Where the robots differ: experiments/robot_scenes.md
      - Planning with each robot: experiments/robot_planning.md
      - The robot preset: experiments/robot_preset.md
      - Another simulator's labels: experiments/peer_labels.md
      - Relabelled at 4 ms: experiments/relabel.md
      - Label repeatability: experiments/label_noise.md
      - Passes during the hold: experiments/settle_passes.md
      - Climbing and downhill: experiments/downhill.md
      - Clipping tall jumps: experiments/clip_jumps.md
      - Tokenisation: experiments/tokenisation.md
      - A deeper teacher: experiments/teacher_depth.md
      - The height channel: experiments/height_channel.md
      - Data or training: experiments/data_scaling.md
      - Leave-kind-out: experiments/leave_kind_out.md
      - Pattern-balanced distillation: experiments/distill_fit.md
      - The cost frontier: experiments/student_frontier.md
      - Exact symmetry: experiments/student_checks.md
      - Student width and epoch: experiments/student_width.md
      - A better teacher: experiments/teacher_x2_students.md
      - Training without bf16: experiments/student_train_speed.md
      - Unlabelled terrain: experiments/unlabelled_distill.md
      - Where "go" starts: experiments/decision_threshold.md
      - The unseen penalty: experiments/unseen_penalty.md
      - Sensor maps: experiments/sensor_maps.md
      - Held-out tiles: experiments/held_out_tiles.md
      - Speed of earlier students: experiments/speed_history.md
      - Planning: experiments/planning.md
      - The path follower: experiments/follower.md
      - Backing up: experiments/reverse.md
      - Closed-loop navigation: experiments/navigate.md
      - The loop at scale: experiments/navigate_scale.md
      - The loop over ROS 2: experiments/ros2.md
  - Design: design.md
  - API reference: api.md
  - Changelog: changelog.md
