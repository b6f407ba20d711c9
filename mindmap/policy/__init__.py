"""The policy: a 3D Diffuser Actor-style denoising transformer over RGB-D and reconstruction tokens.

geometry (rotations), attention (rotary 3D), fps (farthest point sampling), schedules (DDPM/DDIM),
model (the network and the `Policy` wrapper with its loss and sampler), synthetic (test data).
"""
