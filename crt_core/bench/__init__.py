"""Speed benchmarks (``crt bench``): ratios measured side by side in one run, never a timing assertion.

    :mod:`.suite`          the benchmark suite and its report
    :mod:`.training`       training throughput per method, and the LSTM fast path against its reference
    :mod:`.feature_cache`  feature extraction against a cache hit, and bf16 against fp32
    :mod:`.bf16_choice`    the CPU's capability and the bf16/fp32 training-step ratio that train.bf16=auto follows
    :mod:`.timing`         interleaved timers and random feature batches
"""
