#!/usr/bin/python3
"""Independent StVK oracle: GetFEM (Debian python3-getfem) computes the St Venant-Kirchhoff
energy and its gradient for a tet mesh and a deformed state. GetFEM's own
Saint_Venant_Kirchhoff potential returns 1e200 for inverted tets, so the energy is written in
GWFL as its polynomial: mu |E|^2 + lambda/2 tr(E)^2, E = Green_Lagrangian(I + grad u).

Input (text, in the file named by the first argument): n_nodes n_tets lambda mu, then n_nodes lines "x y z X Y Z" (rest and
deformed), then n_tets lines "a b c d". Output: the energy, then n_nodes lines "gx gy gz"."""
import sys

import getfem as gf
import numpy as np

with open(sys.argv[1]) as f:
    words = f.read().split()
n, t = int(words[0]), int(words[1])
lam, mu = float(words[2]), float(words[3])
vals = np.array(words[4:4 + 6 * n], dtype=float).reshape(n, 6)
tets = np.array(words[4 + 6 * n:4 + 6 * n + 4 * t], dtype=int).reshape(t, 4)
rest, deformed = vals[:, :3], vals[:, 3:]

m = gf.Mesh('empty', 3)
gt = gf.GeoTrans('GT_PK(3,1)')
for tet in tets:
    m.add_convex(gt, rest[tet].T)
mfu = gf.MeshFem(m, 3)
mfu.set_fem(gf.Fem('FEM_PK(3,1)'))
# The density is a polynomial of degree 4 in the (per-tet constant) gradient: any rule is exact.
mim = gf.MeshIm(m, gf.Integ('IM_TETRAHEDRON(1)'))

# GetFEM numbers its dofs itself: match each dof to our node by its rest position.
index = {tuple(np.round(p, 9)): i for i, p in enumerate(rest)}
dof_nodes = mfu.basic_dof_nodes().T
node_of_dof = np.array([index[tuple(np.round(p, 9))] for p in dof_nodes])
comp_of_dof = np.arange(mfu.nbdof()) % 3
U = deformed[node_of_dof, comp_of_dof] - rest[node_of_dof, comp_of_dof]

md = gf.Model('real')
md.add_fem_variable('u', mfu)
md.set_variable('u', U)
md.add_initialized_data('lam', [lam])
md.add_initialized_data('mu', [mu])
E = 'Green_Lagrangian(Id(meshdim)+Grad_u)'
expr = 'mu*Norm_sqr(%s) + 0.5*lam*sqr(Trace(%s))' % (E, E)
energy = gf.asm_generic(mim, 0, expr, -1, md)
grad_dofs = gf.asm_generic(mim, 1, expr, -1, md)
grad = np.zeros((n, 3))
grad[node_of_dof, comp_of_dof] = grad_dofs
print('%.17g' % energy)
for g in grad:
    print('%.17g %.17g %.17g' % tuple(g))
