# Graph-wide parameters. Units as in the embodiment files.
/**:
  ros__parameters:
    default_embodiment: franka_panda
    candidate_budget: 4000                 # candidates generated per (asset, skill) when a request says 0
    max_candidate_budget: 100000           # requests above this are refused
    validator_batch: 64                    # candidates per validation request
    max_concurrent_requests: 2             # annotations run at once, sharing the validator pool
    service_timeout: 600.0                 # s, per stage call
    output_dir: annotations                # bags go under this directory (relative: to the working dir)
    asset_roots: []                        # empty: any readable path
