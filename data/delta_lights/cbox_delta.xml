<!-- The Cornell box of data/mitsuba_scenes/cbox lit only by delta lights: a point light under the
     ceiling, a spot on the small box and a directional light through the open front (path
     tracing to depth 6, so their indirect light counts). Written for jaxpt's tests; rendered by
     Mitsuba 3 in experiments/make_delta_lights_reference.py. -->
<scene version="3.0.0">
    <default name="spp" value="128"/>
    <default name="res" value="32"/>
    <path value="../mitsuba_scenes/cbox"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="fov" value="39.3077"/>
        <transform name="to_world">
            <lookat origin="278, 273, -800" target="278, 273, -799" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.73, 0.73, 0.70"/></bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.57, 0.04, 0.04"/></bsdf>
    <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.10, 0.45, 0.06"/></bsdf>
    <shape type="obj"><string name="filename" value="meshes/cbox_floor.obj"/><ref id="white"/></shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_ceiling.obj"/><ref id="white"/></shape>
    <!-- the unlit luminaire covers the ceiling's hole, whose rim is a second, coplanar face (ties) -->
    <shape type="obj">
        <string name="filename" value="meshes/cbox_luminaire.obj"/>
        <transform name="to_world"><translate x="0" y="-0.5" z="0"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_back.obj"/><ref id="white"/></shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_greenwall.obj"/><ref id="green"/></shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_redwall.obj"/><ref id="red"/></shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_smallbox.obj"/><ref id="white"/></shape>
    <shape type="obj"><string name="filename" value="meshes/cbox_largebox.obj"/><ref id="white"/></shape>
    <emitter type="point" id="bulb">
        <point name="position" x="300" y="480" z="300"/>
        <rgb name="intensity" value="150000, 130000, 100000"/>
    </emitter>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="400, 540, 100" target="185, 100, 169" up="0, 0, 1"/>
        </transform>
        <rgb name="intensity" value="200000, 220000, 300000"/>
        <float name="cutoff_angle" value="18"/>
        <float name="beam_width" value="10"/>
    </emitter>
    <emitter type="directional" id="sun">
        <vector name="direction" x="0.25" y="-0.45" z="1"/>
        <rgb name="irradiance" value="0.6, 0.5, 0.35"/>
    </emitter>
</scene>
