import torch

torch.set_num_threads(1)  # as in the trainer's tests: one thread per process on a small machine
