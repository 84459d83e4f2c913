"""The XDMF side file of run.h5 (ParaView: the Xdmf3 reader), rewritten whole after each frame."""
from __future__ import annotations

from pathlib import Path

from .runfolder import replace_atomically

FIELDS = {"position": 2, "velocity": 2, "density": 0, "pressure": 0}  # per frame (io.py)


def write_xdmf(h5_path, times, n: int):
    """A temporal collection of polyvertex grids pointing into run.h5 (ParaView: Xdmf3 reader)."""
    name = Path(h5_path).name
    n_frames = len(times)
    grids = []
    for k in range(n_frames):
        def item(ds, dim):
            dims = f"{n} {dim}" if dim else f"{n}"
            full = f"{n_frames} {n} {dim}" if dim else f"{n_frames} {n}"
            start = f"{k} 0 0" if dim else f"{k} 0"
            count = f"1 {n} {dim}" if dim else f"1 {n}"
            stride = "1 1 1" if dim else "1 1"
            return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}">'
                    f'<DataItem Dimensions="3 {3 if dim else 2}" Format="XML">{start} {stride} {count}</DataItem>'
                    f'<DataItem Dimensions="{full}" NumberType="Float" Precision="4" Format="HDF">'
                    f'{name}:/{ds}</DataItem></DataItem>')
        attrs = "".join(
            f'<Attribute Name="{ds}" AttributeType="{"Vector" if dim else "Scalar"}" Center="Node">'
            f'{item(ds, dim)}</Attribute>' for ds, dim in FIELDS.items() if ds != "position")
        grids.append(
            f'<Grid Name="frame{k}" GridType="Uniform"><Time Value="{times[k]:.6g}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="XY">{item("position", 2)}</Geometry>{attrs}'
            f'<Attribute Name="phase" AttributeType="Scalar" Center="Node">'
            f'<DataItem Dimensions="{n}" NumberType="Int" Precision="1" Format="HDF">{name}:/phase'
            f'</DataItem></Attribute></Grid>')
    text = ('<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="run" GridType="Collection" CollectionType="Temporal">'
            + "\n".join(grids) + "</Grid></Domain></Xdmf>\n")
    replace_atomically(Path(h5_path).with_suffix(".xdmf"), lambda fh: fh.write(text.encode()),
                       durable=False)

