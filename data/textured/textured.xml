<?xml version="1.0" encoding="utf-8"?>
<!-- The bundled Cornell box with bitmap textures (the test scene of jaxpt's textures):
     the back wall is a rectangle (uv ((x+1)/2, (y+1)/2)) with texture.png, clamped at its edges;
     the floor an OBJ whose vt span [-0.5, 1.5] (the texture repeats); the ceiling a PLY with u, v,
     read raw (no sRGB decoding). texture.png is 16x12 8-bit sRGB.
     jaxpt: jaxpt.load_scene("data/textured/textured.xml")
     Mitsuba 3: mitsuba data/textured/textured.xml -D spp=1024 -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>

    <integrator type="path">
        <integer name="max_depth" value="-1"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.9" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
    </bsdf>
    <bsdf type="diffuse" id="green">
        <rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/>
    </bsdf>
    <bsdf type="diffuse" id="back">
        <texture type="bitmap" name="reflectance">
            <string name="filename" value="texture.png"/>
            <string name="wrap_mode" value="clamp"/>
        </texture>
    </bsdf>
    <bsdf type="diffuse" id="floor">
        <texture type="bitmap" name="reflectance">
            <string name="filename" value="texture.png"/>
            <string name="wrap_mode" value="repeat"/>
        </texture>
    </bsdf>
    <bsdf type="diffuse" id="ceiling">
        <texture type="bitmap" name="reflectance">
            <string name="filename" value="texture.png"/>
            <boolean name="raw" value="true"/>
        </texture>
    </bsdf>

    <shape type="obj">
        <string name="filename" value="../cornell/light.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="18.387, 13.9873, 6.75357"/>
        </emitter>
    </shape>
    <shape type="obj">
        <string name="filename" value="floor_uv.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="floor"/>
    </shape>
    <shape type="ply">
        <string name="filename" value="ceiling_uv.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="ceiling"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world">
            <translate z="-1"/>
        </transform>
        <ref id="back"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="../cornell/green-wall.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="green"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="../cornell/red-wall.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="red"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="../cornell/small-box.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="../cornell/large-box.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
</scene>
