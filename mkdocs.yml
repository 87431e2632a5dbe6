site_name: wlocomotion
site_description: Quadruped locomotion learning on batched Newton + MuJoCo-Warp worlds, as TorchRL environments
theme:
  name: material
nav:
  - Home: index.md
  - Tutorials:
      - 1 · First environment: tutorials/01_first_env.md
      - 2 · Train a PPO teacher: tutorials/02_train_teacher.md
      - 3 · Estimator and student: tutorials/03_estimator_and_student.md
      - 4 · SpotDog on a slope with TD3: tutorials/04_spotdog_td3.md
      - 5 · Deploy on the Jetson (digital twin): tutorials/05_deploy_jetson.md
      - 6 · The operator console: tutorials/06_operator_console.md
  - Train a policy the robot can run: robot_policy.md
  - Robots: robots.md
  - Safety (robot runtime): safety.md
  - Performance: performance.md
  - Design: design.md
  - API reference: api.md
  - Results:
      - PPO teacher (H100): results/ppo_teacher_gpu.md
      - PPO teacher (CPU, interim): results/ppo_teacher_cpu.md
      - Table 4 and the student: results/table4.md
      - Table 4, the attempts at the missed cells: results/table4_experiments.md
      - Gait similarity (CPU): results/gait_similarity.md
      - SpotDog TD3: results/spotdog.md
      - Sim-to-sim (native MuJoCo): results/sim2sim.md
      - Runtime benchmarks (CPU): results/bench_runtime_cpu.md
      - Digital-twin benchmark (CPU): results/bench_twin_cpu.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - tables
  - admonition
  - pymdownx.superfences:
      relaxed_headers: true  # the tutorials' "python continuation" fences (pytest-markdown-docs) are code blocks too
