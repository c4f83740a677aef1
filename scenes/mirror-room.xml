<!-- Three metal spheres on a metal floor under a light panel and a dim
     sky: every lobe is delta, so the scene of the `no-light-sampling` and
     `no-mixed-lobes` switches (and of `no-transmission`). -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="256"/>

    <integrator type="timebound">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.6, 5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="sphere">
        <point name="center" x="-1.3" y="0.6" z="0"/>
        <float name="radius" value="0.6"/>
        <bsdf type="conductor">
            <string name="material" value="Au"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0" y="0.6" z="-0.4"/>
        <float name="radius" value="0.6"/>
        <bsdf type="conductor">
            <string name="material" value="Cr"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.3" y="0.6" z="0"/>
        <float name="radius" value="0.6"/>
        <bsdf type="conductor">
            <string name="material" value="Cu"/>
        </bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="6"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="conductor">
            <string name="material" value="Al"/>
            <rgb name="specular_reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>
    <!-- The panel is a mirror too (an emitter's surface has a BSDF). -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale x="1.5" y="0.6" z="1"/>
            <rotate x="1" angle="90"/>
            <translate x="0" y="3" z="0.5"/>
        </transform>
        <bsdf type="conductor"/>
        <emitter type="area">
            <rgb name="radiance" value="12, 11, 9"/>
        </emitter>
    </shape>
    <emitter type="constant">
        <rgb name="radiance" value="0.15, 0.2, 0.3"/>
    </emitter>
</scene>
