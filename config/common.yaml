# Graph-wide parameters. Units as in the embodiment files.
/**:
  ros__parameters:
    default_embodiment: franka_panda
    candidate_budget: 4000                 # candidates generated per (asset, skill) when a request says 0
    max_candidate_budget: 100000           # requests above this are refused
    validator_batch: 64                    # most candidates per validation request (fewer: every validator gets work)
    max_concurrent_requests: 2             # annotations run at once, sharing the optimizer and validator pools
    max_queued_requests: 4                 # more wait for a slot; beyond that a request is answered "busy"
    service_timeout: 600.0                 # s, per stage call and per optimizer or validator batch
    worker_wait: 60.0                      # s a request waits for a validator or optimizer to appear (a restart takes a few)
    output_dir: annotations                # bags go under this directory (relative: to the working dir)
    asset_roots: []                        # folders assets and bags may be read from; empty: any
                                           # readable path (`aa up` passes its --asset-root folders)
    assets:                                # what loading one asset may cost (aa_vl_node, aa_rollout_node)
      max_file_mb: 256.0                   # the asset file and every mesh it references
      max_faces: 2000000                   # triangles of all its meshes
      max_memory_mb: 6144                  # address space of the child process that loads it
      load_timeout: 180.0                  # s to parse it and load it into PyBullet
    # aa_rollout_node (the arm, protocol and scene are the embodiment file's arm/execution/scene blocks)
    max_episodes: 10000                    # collections asking for more episodes per policy are refused
    episode_timeout: 600.0                 # s an episode may take before its worker is killed
    vqa: true                              # VQA pairs (JSON lines) beside each rollout bag
    # Language backend of aa_vl_node. "offline" needs no network and no weights and marks what it
    # cannot know as unknown; "openai" talks to any OpenAI-compatible chat-completions server with
    # image inputs (Qwen-VL served by vLLM, Ollama or llama.cpp), falling back to offline per answer.
    vlm:
      backend: offline
      endpoint: ""                         # e.g. http://localhost:8000/v1
      model: ""                            # e.g. Qwen/Qwen2.5-VL-7B-Instruct
      api_key_env: ""                      # name of the environment variable with the key, if any
      timeout: 60.0                        # s per request
    grounding:
      views: 8                             # orbit views around the bounding-box centre
      width: 320
      height: 240
      min_coverage: 0.95                   # of mesh samples within coverage_eps of the fused cloud
      coverage_eps: 0.01                   # fraction of the bounding-box diagonal
      min_voxel_iou: 0.8
      max_extra_views: 8                   # next-best views added when coverage falls short
      max_points: 80000                    # fused cloud after farthest point sampling
      keypoints: 32
