"""Pure-torch sparse 3D tensors, voxelisation and sparse convolution.

Batching convention (the one place it is written down)
------------------------------------------------------
A batch of B point clouds is stored *concatenated* along dim 0 plus an ``offsets`` vector:

* points ``(N, 3)`` float, features ``(N, F)`` float: the rows of sample ``b`` are
  ``offsets[b]:offsets[b + 1]``;
* ``offsets`` ``(B + 1,)`` int64, non-decreasing, ``offsets[0] == 0`` and ``offsets[-1] == N``
  (a sample with no point has two equal neighbouring offsets).

After voxelisation a batch is a `SparseTensor`: features ``(M, C)`` float and integer coordinates
``(M, 4)`` int64 laid out as ``(batch, x, y, z)``. The batch index lives in column 0, so the
convolutions never mix samples. Voxels come out of `voxelize` sorted by ``(batch, x, y, z)``, hence
the voxels of one sample are contiguous as well, and `Voxelized.offsets` gives their ``(B + 1,)``
offsets in the same convention. ``Voxelized.inverse`` ``(N,)`` int64 maps every point to its voxel,
so ``voxel_features[inverse]`` brings per-voxel predictions back to the points.

Coordinates are in units of the tensor's own grid: a strided (downsampling) convolution maps
``c -> floor(c / 2)`` and doubles ``SparseTensor.stride`` (1, 2, 4, 8, 16 in a MinkUNet). Spatial
coordinates must lie in ``[-2**15 + 64, 2**15 - 64)`` and the batch index in ``[0, 2**15)``: they
are packed into one int64 key of 15 + 3 x 16 bits (see `hashing`).

Modules: `tensor` (`SparseTensor`, `KernelMapCache`, offsets <-> batch index), `voxelize` (`VoxelSpec`,
`voxelize`), `hashing` (the packed keys and the neighbour search), `kernel_map`, `scatter` (the CSR sums of a
map's pairs on a CPU), `functional` (the convolutions as functions),
`nn` (their modules). Import a name from the module that defines it.
"""
